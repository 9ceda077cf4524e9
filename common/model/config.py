"""Run configuration: a TOML table + ``--set key=value`` overrides + ``--seed``, validated (pure).

:func:`resolve` returns the *resolved* config, a plain JSON-able dict holding
every parameter (it is the trace header's ``config``). ``searchers`` in it is
always the list ``[{"id", "pd", "pf"}, ...]`` sorted by id; the input may give
either the homogeneous table (``searchers.count``, ``searchers.pd``,
``searchers.pf``), a ``[[searchers.each]]`` list, or that resolved list, so a
header's config can be fed back in. Every invalid value raises
:class:`ConfigError` with one line naming the key, the value and what is allowed.
Reading a config *file* is :mod:`common.contract.configfile`.
"""

from __future__ import annotations

import copy
import math
import tomllib
from typing import Any

from common.errors import ConfigError
from common.model.protocol import check_name
from common.model.strategies import strategy_family

# or a plug-in: common.model.protocol
SEARCHER_POLICIES = ("lookahead", "greedy", "max_coverage", "random", "expected_peak")
TARGET_POLICIES = ("learned", "random", "max_distance")
DETECTION_RULES = ("max_cell", "total", "non_peak")  # common.model.detection.detection
# the server's belief: the paper's per-cell Bernoulli grid, or one normalised distribution over the target's cell
# (docs/modelling.md, "The categorical belief"); the default is left out of the resolved config (see resolve)
BELIEF_MODELS = ("bernoulli", "categorical")
DEFAULT_BELIEF_MODEL = "bernoulli"
# prediction: "learned" (Algorithm 1), "truth" (the target's own strategy: an oracle bound), or the name of one
# strategy of the family (common.model.strategies.strategy_family), used every step
PREDICTIONS = ("learned", "truth")
TRUTH_STRATEGIES = {"random": "uniform"}  # target_policy -> the family's strategy it plays, where one is defined

DEFAULTS: dict[str, Any] = {
    "grid": [10, 10],
    "alpha": 0.4,
    "initial_belief": 0.5,
    "max_steps": 300,
    "seed": 0,
    "sensing_radius": 1,
    "searcher_mobility": 1,
    "target_mobility": 1,
    "searcher_policy": "lookahead",
    "target_policy": "learned",
    "beta": 0.2,
    "epsilon": 0.05,
    "xi": 0.5,
    "negotiation_rounds": 0,
    "detection_rule": "max_cell",
    "prediction": "learned",
    "belief_model": DEFAULT_BELIEF_MODEL,
    "searchers": {"count": 3, "pd": 0.8, "pf": 0.1},
    "lookahead": {"max_outcomes": 4096, "mc_samples": 512},
    "training": {
        "belief_points": 101,
        "episodes": 24,
        "steps": 40,
        "tolerance": 1e-9,
        "max_iterations": 100000,
        "seed": 0,
    },
    "network": {"deadline_ms": 5000, "join_timeout_ms": 20000, "recover": True, "recover_ms": 1},
}

_TABLES = ("lookahead", "training", "network")
_SEARCHER_KEYS = ("count", "pd", "pf", "each")


def _fail(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"invalid config: {key} = {value!r}: {allowed}")


def parse_value(text: str) -> Any:
    """A ``--set`` value as TOML (``[5,5]``, ``0.3``, ``"random"``); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text




def apply_override(raw: dict, assignment: str) -> None:
    """Apply one ``key=value`` (dotted keys reach into tables) to ``raw`` in place."""
    if "=" not in assignment:
        raise ConfigError(f"invalid --set {assignment!r}: expected key=value")
    key, text = assignment.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    if not all(parts):
        raise ConfigError(f"invalid --set {assignment!r}: empty key part")
    node = raw
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise _fail(key, text, f"{part} is not a table")
        node = child
    node[parts[-1]] = parse_value(text.strip())


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x: Any) -> bool:
    return (isinstance(x, (int, float)) and not isinstance(x, bool)) and math.isfinite(x)


def _int(key: str, value: Any, lo: int, hi: int | None = None) -> int:
    if not _is_int(value) or value < lo or (hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"from {lo} to {hi}"
        raise _fail(key, value, f"must be an integer {rng}")
    return value


def _prob(key: str, value: Any, *, open_low=False, open_high=False) -> float:
    ok = _is_num(value) and (value > 0 if open_low else value >= 0) and (value < 1 if open_high else value <= 1)
    if not ok:
        lo = "(0" if open_low else "[0"
        hi = "1)" if open_high else "1]"
        raise _fail(key, value, f"must be a number in {lo}, {hi}")
    return float(value)


def _sensor(prefix: str, pd: Any, pf: Any) -> tuple[float, float]:
    pd = _prob(f"{prefix}pd", pd)
    pf = _prob(f"{prefix}pf", pf)
    if not pf < pd:
        raise _fail(f"{prefix}pf", pf, f"must be below {prefix}pd ({pd}) (Assumption: 0 <= p_f < p_d <= 1)")
    return pd, pf


def _resolve_searchers(value: Any) -> list[dict]:
    if isinstance(value, list):  # the resolved form
        each = value
        key = "searchers"
    elif isinstance(value, dict):
        unknown = sorted(set(value) - set(_SEARCHER_KEYS))
        if unknown:
            raise _fail(f"searchers.{unknown[0]}", value[unknown[0]], f"unknown key; allowed: {', '.join(_SEARCHER_KEYS)}")
        if "each" in value:
            each = value["each"]
            key = "searchers.each"
            if not isinstance(each, list) or not each:
                raise _fail(key, each, "must be a non-empty list of tables with id, pd, pf")
            if "count" in value and value["count"] != len(each):
                raise _fail("searchers.count", value["count"], f"must equal the length of searchers.each ({len(each)})")
            for shadowed in ("pd", "pf"):
                if shadowed in value:
                    raise _fail(f"searchers.{shadowed}", value[shadowed],
                                "not allowed with searchers.each (give pd, pf per searcher)")
        else:
            count = _int("searchers.count", value.get("count", 3), 1)
            pd, pf = _sensor("searchers.", value.get("pd", 0.8), value.get("pf", 0.1))
            return [{"id": k, "pd": pd, "pf": pf} for k in range(count)]
    else:
        raise _fail("searchers", value, "must be a table (count, pd, pf or each) or a list of {id, pd, pf}")
    out, seen = [], set()
    for n, entry in enumerate(each):
        where = f"{key}[{n}]"
        if not isinstance(entry, dict):
            raise _fail(where, entry, "must be a table with id, pd, pf")
        unknown = sorted(set(entry) - {"id", "pd", "pf"})
        if unknown:
            raise _fail(f"{where}.{unknown[0]}", entry[unknown[0]], "unknown key; allowed: id, pd, pf")
        if not {"id", "pd", "pf"} <= set(entry):
            raise _fail(where, entry, "needs id, pd and pf")
        sid = _int(f"{where}.id", entry["id"], 0)
        if sid in seen:
            raise _fail(f"{where}.id", sid, "must be unique")
        seen.add(sid)
        pd, pf = _sensor(f"{where}.", entry["pd"], entry["pf"])
        out.append({"id": sid, "pd": pd, "pf": pf})
    return sorted(out, key=lambda s: s["id"])


def resolve(raw: dict | None = None, *, overrides: tuple[str, ...] | list[str] = (), seed: int | None = None) -> dict:
    """Merge ``raw`` (a parsed TOML dict) and ``overrides`` over the defaults and validate."""
    raw = copy.deepcopy(raw or {})
    for assignment in overrides:
        apply_override(raw, assignment)
    if seed is not None:
        raw["seed"] = seed
    unknown = sorted(set(raw) - set(DEFAULTS))
    if unknown:
        raise _fail(unknown[0], raw[unknown[0]], f"unknown key; allowed: {', '.join(sorted(DEFAULTS))}")
    cfg: dict[str, Any] = {}
    for key, default in DEFAULTS.items():
        if key in _TABLES:
            given = raw.get(key, {})
            if not isinstance(given, dict):
                raise _fail(key, given, "must be a table")
            bad = sorted(set(given) - set(default))
            if bad:
                raise _fail(f"{key}.{bad[0]}", given[bad[0]], f"unknown key; allowed: {', '.join(sorted(default))}")
            cfg[key] = {**default, **given}
        elif key != "searchers":
            cfg[key] = raw[key] if key in raw else copy.deepcopy(default)  # never alias DEFAULTS

    grid = cfg["grid"]
    if not (isinstance(grid, list) and len(grid) == 2 and all(_is_int(g) and g >= 1 for g in grid)):
        raise _fail("grid", grid, "must be [rows, cols] with integers >= 1")
    cfg["alpha"] = _prob("alpha", cfg["alpha"], open_low=True, open_high=True)
    cfg["max_steps"] = _int("max_steps", cfg["max_steps"], 1)
    cfg["seed"] = _int("seed", cfg["seed"], 0)
    for key in ("sensing_radius", "searcher_mobility", "target_mobility"):
        cfg[key] = _int(key, cfg[key], 0)
    for key, kind, names in (("searcher_policy", "searcher", SEARCHER_POLICIES),
                             ("target_policy", "target", TARGET_POLICIES)):
        if cfg[key] not in names and (why := check_name(kind, cfg[key])) is not None:
            raise _fail(key, cfg[key], f"{why} (built in: {', '.join(names)}; docs/policies.md)")
    cfg["beta"] = _prob("beta", cfg["beta"])
    cfg["epsilon"] = _prob("epsilon", cfg["epsilon"])
    cfg["xi"] = _prob("xi", cfg["xi"], open_high=True)
    cfg["negotiation_rounds"] = _int("negotiation_rounds", cfg["negotiation_rounds"], 0)
    if cfg["detection_rule"] not in DETECTION_RULES:
        raise _fail("detection_rule", cfg["detection_rule"], f"must be one of {', '.join(DETECTION_RULES)}")
    if cfg["belief_model"] not in BELIEF_MODELS:
        raise _fail("belief_model", cfg["belief_model"], f"must be one of {', '.join(BELIEF_MODELS)}")
    if cfg["belief_model"] == DEFAULT_BELIEF_MODEL:
        # left out, so that a default run's trace header, a stored campaign's configs and their hashes are those
        # of the code before the key existed; belief_model(config) reads it
        del cfg["belief_model"]
    names = strategy_family(cfg["target_mobility"])[0]
    if cfg["prediction"] not in (*PREDICTIONS, *names):
        raise _fail("prediction", cfg["prediction"],
                    f"must be learned, truth, or a strategy of the family ({', '.join(names)})")
    if cfg["prediction"] == "truth" and cfg["target_policy"] not in TRUTH_STRATEGIES:
        raise _fail("prediction", "truth", f"the target's own strategy is defined only for target_policy "
                    f"{' or '.join(TRUTH_STRATEGIES)}: the learned target's depends on the predicted belief itself, "
                    "the max_distance target's on its cell and the searchers'")

    cfg["initial_belief"] = _initial_belief(cfg["initial_belief"], grid)
    ib = cfg["initial_belief"]
    if belief_model(cfg) == "categorical" and not (sum(map(sum, ib)) if isinstance(ib, list) else ib) > 0:
        raise _fail("initial_belief", ib if not isinstance(ib, list) else "<list>",
                    "must have a positive sum under belief_model = categorical (it is normalised to one distribution)")
    cfg["searchers"] = _resolve_searchers(raw.get("searchers", DEFAULTS["searchers"]))
    _check_tables(cfg)
    return cfg


def _initial_belief(ib, grid: list[int]):
    """``initial_belief``: one probability, or a 2-D list of them of the grid's shape."""
    if not isinstance(ib, list):
        return _prob("initial_belief", ib)
    rows, cols = grid
    if len(ib) != rows or not all(isinstance(r, list) and len(r) == cols for r in ib):
        raise _fail("initial_belief", "<list>", f"a 2-D list must have shape {rows} x {cols}")
    for r, row in enumerate(ib):
        for c, v in enumerate(row):
            _prob(f"initial_belief[{r}][{c}]", v)
    return [[float(v) for v in row] for row in ib]


def _check_tables(cfg: dict) -> None:
    """The ``lookahead``, ``training`` and ``network`` tables' values (``training.tolerance`` made a float)."""
    la = cfg["lookahead"]
    _int("lookahead.max_outcomes", la["max_outcomes"], 1)
    _int("lookahead.mc_samples", la["mc_samples"], 1)
    tr = cfg["training"]
    _int("training.belief_points", tr["belief_points"], 2)
    _int("training.episodes", tr["episodes"], 1)
    _int("training.steps", tr["steps"], 1)
    _int("training.max_iterations", tr["max_iterations"], 1)
    _int("training.seed", tr["seed"], 0)
    if not (_is_num(tr["tolerance"]) and tr["tolerance"] > 0):
        raise _fail("training.tolerance", tr["tolerance"], "must be a number > 0")
    tr["tolerance"] = float(tr["tolerance"])
    net = cfg["network"]
    _int("network.deadline_ms", net["deadline_ms"], 1)
    _int("network.join_timeout_ms", net["join_timeout_ms"], 1)
    if not isinstance(net["recover"], bool):
        raise _fail("network.recover", net["recover"], "must be true or false")
    _int("network.recover_ms", net["recover_ms"], 1, 10_000)


def belief_model(config: dict) -> str:
    """The resolved config's ``belief_model`` (absent means the default, ``bernoulli``)."""
    return config.get("belief_model", DEFAULT_BELIEF_MODEL)


def expectation_rule(config: dict) -> str:
    """How the lookahead takes its expectation, for the trace header."""
    la = config["lookahead"]
    return (f"exact enumeration while joint outcomes <= {la['max_outcomes']}, "
            f"else Monte Carlo with {la['mc_samples']} samples from the searcher's policy stream")

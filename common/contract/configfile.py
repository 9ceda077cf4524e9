"""Config files (docs/contracts.md, "Config"): a run's TOML file, and the scenarios of a campaign file.

A run config file holds the keys :func:`common.model.config.resolve` knows. A
campaign (experiment) file, such as ``E1.toml``, holds ``[experiment]``, a
shared ``[config]`` and ``[[scenario]]`` entries whose keys are merged over it
(:func:`scenario_configs`), and optionally a ``[sweep]`` of config keys: each
scenario is then run for every combination of their values (a cartesian product).
A scenario may carry its own ``sweep`` (merged key by key over the file's) and its own
``runs`` (over ``experiment.runs``); neither is a config key.
Given to a command that runs one config, a campaign file with one scenario is that
scenario's config; one with several is refused in one line that says what to run instead.
"""

from __future__ import annotations

import copy
import itertools
import tomllib
from pathlib import Path
from typing import NamedTuple

from common.errors import ConfigError
from common.model.config import resolve

CAMPAIGN_TABLES = ("experiment", "config", "scenario", "sweep")


def load_file(path: str | Path) -> dict:
    """The TOML table of ``path``; a missing or malformed file is one :class:`ConfigError`."""
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a folder") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None


def deep_merge(base: dict, over: dict) -> dict:
    """``base`` with ``over`` merged in, tables key by key (neither is changed)."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def is_campaign_file(raw: dict) -> bool:
    return "experiment" in raw or "scenario" in raw


def set_key(table: dict, dotted: str, value) -> None:
    """``table[a][b] = value`` for ``dotted = "a.b"`` (tables made as needed)."""
    *path, last = dotted.split(".")
    for part in path:
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise ConfigError(f"cannot set {dotted}: {part} is not a table")
    table[last] = value


def sweep_combinations(sweep, *, path: str | Path, where: str = "sweep") -> list[tuple[tuple[str, object], ...]]:
    """The combinations of a sweep table (``key = [values]``), in its order; ``[()]`` for an empty one."""
    if not isinstance(sweep, dict):
        raise ConfigError(f"{path}: {where} must be a table of config keys and lists of values")
    for key, values in sweep.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: {where}.{key} = {values!r}: must be a non-empty list of values")
    return [tuple(zip(sweep, combo)) for combo in itertools.product(*sweep.values())]


def _value_text(value) -> str:
    return value if isinstance(value, str) else repr(value)


class ScenarioEntry(NamedTuple):
    name: str
    label: str
    table: dict  # the unresolved config
    runs: int | None  # the scenario's own run count; None: the experiment's


_SCENARIO_META = ("name", "label", "sweep", "runs")


def scenario_configs(raw: dict, *, path: str | Path) -> list[ScenarioEntry]:
    """Every ``[[scenario]]`` of a campaign file, in file order; with a sweep (the file's ``[sweep]`` with the
    scenario's own ``sweep`` merged over it), the scenario once per combination, named ``scenario[key=value,...]``."""
    unknown = sorted(set(raw) - set(CAMPAIGN_TABLES))
    if unknown:
        raise ConfigError(f"{path}: unknown table {unknown[0]!r}; allowed: {', '.join(CAMPAIGN_TABLES)}")
    entries = raw.get("scenario", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: no [[scenario]] entries")
    shared_sweep = raw.get("sweep", {})
    sweep_combinations(shared_sweep, path=path)  # checked even when every scenario overrides it
    out, names = [], set()
    for n, entry in enumerate(entries):
        name = entry.get("name") if isinstance(entry, dict) else None
        if not isinstance(name, str) or not name or "/" in name or name in names:
            raise ConfigError(f"{path}: scenario[{n}].name = {name!r}: must be a unique non-empty name without '/'")
        names.add(name)
        runs = entry.get("runs")
        if runs is not None and (not isinstance(runs, int) or isinstance(runs, bool) or runs < 1):
            raise ConfigError(f"{path}: scenario {name}: runs = {runs!r}: must be an integer >= 1")
        own_sweep = entry.get("sweep", {})
        if not isinstance(own_sweep, dict):
            raise ConfigError(f"{path}: scenario {name}: sweep must be a table of config keys and lists of values")
        combos = sweep_combinations({**shared_sweep, **own_sweep}, path=path, where=f"scenario {name}: sweep")
        own = {k: v for k, v in entry.items() if k not in _SCENARIO_META}
        label = str(entry.get("label", name))
        for combo in combos:
            table = deep_merge(raw.get("config", {}), own)
            for key, value in combo:
                set_key(table, key, copy.deepcopy(value))
            tag = ",".join(f"{key}={_value_text(value)}" for key, value in combo)
            out.append(ScenarioEntry(f"{name}[{tag}]" if tag else name, f"{label} [{tag}]" if tag else label,
                                     table, runs))
    return out


def run_table(path: str | Path) -> dict:
    """The unresolved config of one run in ``path``: a run config file, or a campaign file with one scenario."""
    raw = load_file(path)
    if not is_campaign_file(raw):
        return raw
    scenarios = scenario_configs(raw, path=path)
    if len(scenarios) == 1:
        return scenarios[0].table
    experiment = raw.get("experiment", {}).get("id", Path(path).stem)
    names = ", ".join(entry.name for entry in scenarios)
    raise ConfigError(f"{path} is a campaign file with {len(scenarios)} scenarios ({names}), not one run's config: "
                      f"run `mts campaign {experiment}`, or give one scenario's keys with --set")


def load(path: str | Path | None = None, *, overrides=(), seed: int | None = None) -> dict:
    """Read ``path`` (optional; see :func:`run_table`), apply ``overrides`` and ``seed``, validate."""
    return resolve(run_table(path) if path else {}, overrides=overrides, seed=seed)

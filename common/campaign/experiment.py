"""The campaign's experiments: experiment files, their scenarios' configs, and the seed of every run.

- Experiments are TOML files ``common/campaign/experiments/E1.toml`` .. ``E6.toml`` (E1..E4 the paper's,
  E5 the sensitivity study, E6 the belief-model study): an ``[experiment]`` table (id, title, runs, traces, claim,
  heatmap_steps, readings), a ``[config]`` table of config keys shared by all scenarios, and ``[[scenario]]``
  entries (name, label and their own config keys). A scenario's config = ``[config]`` merged
  with the scenario's keys, then ``--config FILE``, then ``--set`` overrides,
  resolved and validated by :mod:`common.model.config`.
- Seeds: run ``k`` of every scenario of experiment ``E`` uses seed
  ``run_seed(E, k)`` (see there), the same for all scenarios of ``E``: the
  scenarios are compared on common random numbers (the target starts in the
  same cell in run ``k`` of each; every stream is the same where the
  configs agree), which makes the comparisons paired.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from common.contract import configfile
from common.errors import ConfigError
from common.model import config as config_mod

PAPER_IDS = ("E1", "E2", "E3", "E4")  # the paper's experiments: ``mts campaign all``
EXPERIMENT_IDS = (*PAPER_IDS, "E5", "E6")  # and the studies beyond the paper (docs/experiments.md)

_EXPERIMENT_KEYS = {"id", "title", "runs", "traces", "claim", "heatmap_steps", "readings"}


def default_experiments_dir() -> Path:
    """The paper's experiment files, shipped with the package: ``common/campaign/experiments/``."""
    return Path(__file__).resolve().parent / "experiments"


def run_seed(experiment: str, run: int, *, campaign_seed: int = 0) -> int:
    """The seed of run ``run`` of every scenario of ``experiment``:
    the first 4 bytes (little endian) of ``sha256("mts-campaign:<campaign_seed>:<experiment>:<run>")``."""
    digest = hashlib.sha256(f"mts-campaign:{campaign_seed}:{experiment}:{run}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


@dataclass(frozen=True)
class Scenario:
    experiment: str
    name: str
    label: str
    config: dict  # resolved, with seed 0 (each run sets its own)
    runs: int  # runs of this scenario (its own ``runs``, else the experiment's)


@dataclass(frozen=True)
class Experiment:
    id: str
    title: str
    runs: int
    traces: bool
    claim: str
    heatmap_steps: tuple[int, ...]
    scenarios: tuple[Scenario, ...] = field(default_factory=tuple)
    # (detection_rule, alpha) pairs every run is scored for: runs go on after their own detection until each
    # reading has detected (or max_steps), and their curve lines carry the first step of each (model.readings)
    readings: tuple[tuple[str, float], ...] = ()


def _readings(spec, *, path: Path) -> tuple[tuple[str, float], ...]:
    """``experiment.readings = {detection_rule = [...], alpha = [...]}``: every pair of the two lists."""
    if spec is None:
        return ()
    if not isinstance(spec, dict) or set(spec) != {"detection_rule", "alpha"}:
        raise ConfigError(f"{path}: experiment.readings must be a table with the lists detection_rule and alpha")
    rules, alphas = spec["detection_rule"], spec["alpha"]
    if not (isinstance(rules, list) and rules and all(r in config_mod.DETECTION_RULES for r in rules)):
        raise ConfigError(f"{path}: experiment.readings.detection_rule = {rules!r}: must be a non-empty list of "
                          f"{', '.join(config_mod.DETECTION_RULES)}")
    if not (isinstance(alphas, list) and alphas and all(
            isinstance(a, (int, float)) and not isinstance(a, bool) and 0 < a < 1 for a in alphas)):
        raise ConfigError(f"{path}: experiment.readings.alpha = {alphas!r}: must be a non-empty list of numbers "
                          "in (0, 1)")
    return tuple((str(r), float(a)) for r in rules for a in alphas)


def load_experiment(experiment_id: str, *, directory: Path | None = None, extra: dict | None = None,
                    overrides: Iterable[str] = ()) -> Experiment:
    """Read ``<directory>/<id>.toml`` and resolve every scenario's config (``extra`` then ``overrides`` on top)."""
    directory = Path(directory) if directory else default_experiments_dir()
    path = directory / f"{experiment_id}.toml"
    if not path.exists():
        raise ConfigError(f"experiment file not found: {path} (give the folder with --experiments-dir DIR)")
    raw = configfile.load_file(path)
    meta = raw.get("experiment", {})
    bad = sorted(set(meta) - _EXPERIMENT_KEYS)
    if bad:
        raise ConfigError(f"{path}: unknown key experiment.{bad[0]}; allowed: {', '.join(sorted(_EXPERIMENT_KEYS))}")
    if meta.get("id", experiment_id) != experiment_id:
        raise ConfigError(f"{path}: experiment.id = {meta['id']!r} does not match the file name")
    runs = meta.get("runs", 100)
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise ConfigError(f"{path}: experiment.runs = {runs!r}: must be an integer >= 1")
    readings = _readings(meta.get("readings"), path=path)
    scenarios = []
    for entry in configfile.scenario_configs(raw, path=path):
        try:
            resolved = config_mod.resolve(configfile.deep_merge(entry.table, extra or {}), overrides=list(overrides),
                                          seed=0)
        except ConfigError as exc:
            raise ConfigError(f"{experiment_id}/{entry.name}: {exc}") from None
        scenarios.append(Scenario(experiment_id, entry.name, entry.label, resolved, entry.runs or runs))
    return Experiment(
        id=experiment_id, title=str(meta.get("title", experiment_id)), runs=runs,
        traces=bool(meta.get("traces", False)), claim=str(meta.get("claim", "")),
        heatmap_steps=tuple(int(x) for x in meta.get("heatmap_steps", (10, 30, 40))), scenarios=tuple(scenarios),
        readings=readings,
    )

"""``mts campaign``: the paper's experiments (docs/experiments.md, "Running a campaign") as resumable Monte Carlo runs.

This is an edge module (it reads and writes files); the statistics are in
:mod:`common.campaign.analysis`, the figures in :mod:`common.campaign.figures`, the report text in
:mod:`common.campaign.report`.

- Experiments are TOML files ``common/campaign/experiments/E1.toml`` .. ``E4.toml``: an
  ``[experiment]`` table (id, title, runs, traces, claim), a ``[config]`` table
  of config keys shared by all scenarios, and ``[[scenario]]`` entries (name,
  label and their own config keys). A scenario's config = ``[config]`` merged
  with the scenario's keys, then ``--config FILE``, then ``--set`` overrides,
  resolved and validated by :mod:`common.model.config`.
- Seeds: run ``k`` of every scenario of experiment ``E`` uses seed
  ``run_seed(E, k)`` (see there), the same for all scenarios of ``E``: the
  scenarios are compared on common random numbers (the target starts in the
  same cell in run ``k`` of each; every stream is the same where the
  configs agree), which makes the comparisons paired.
- Phase 1 tables are trained once per distinct training config (in parallel,
  before any run), cached by config hash (:func:`common.runtime.tables.target_value`),
  and handed to every run of that config.
- Runs are spread over ``jobs`` spawned worker processes (or a Dask cluster);
  workers compute and return, only this process writes. A finished run is a
  line of ``results.csv`` (written last, after its curve line and its trace),
  so a rerun into the same folder skips it; a run cut short is redone, and a
  line cut short by a crash is dropped when the folder is reopened.

Output folder: ``results.csv`` (one row per run, :data:`CSV_COLUMNS`),
``curves.jsonl`` (per run: total posterior entropy, max cell entropy and
argmax == target per step, the steps per predicted strategy, the readings' scores),
``configs.json`` (the resolved configs per scenario), ``traces/<E>/<scenario>/run-NNNN/trace.jsonl``
for runs that keep their trace (E1, or all with ``--traces``), ``figures/*.png`` and ``report.md``.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import io
import json
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.campaign.report import write_outputs
from common.contract import configfile
from common.contract.rundir import write_json
from common.contract.trace import dumps
from common.errors import ConfigError, RunError
from common.model import config as config_mod
from common.model.detection import argmax_cell, empirical_rho
from common.model.readings import ReadingScorer
from common.model.records import header_record
from common.model.sim import Simulation
from common.model.target_learning import TargetValue, training_hash
from common.runtime.tables import cache_dir, load_table, save_table, target_value
from common.runtime.warmup import warm_up

PAPER_IDS = ("E1", "E2", "E3", "E4")  # the paper's experiments: ``mts campaign all``
EXPERIMENT_IDS = (*PAPER_IDS, "E5")  # and the sensitivity study beyond the paper (docs/experiments.md)

CSV_COLUMNS = (
    "experiment", "scenario", "run", "searcher_policy", "target_policy", "pd", "pf", "m", "seed",
    "detected_at", "correct", "final_entropy", "steps", "wall_s", "cpu_s",
    "max_steps", "rho", "mean_cells", "mean_lambda", "training_hash", "monte_carlo",
)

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


# ---------------------------------------------------------------------------------------------
# Work done in the workers (spawned processes or Dask): compute and return, write nothing.

def train_table(config: dict) -> TargetValue:
    """Phase 1 for ``config``, from the local cache or trained and cached there."""
    return target_value(config, quiet=True)


def execute_run(spec: dict, value: TargetValue) -> dict:
    """One simulation of ``spec["config"]`` (seed included); returns its CSV row, curve and trace lines.

    The trace lines (``spec["keep_trace"]``) are exactly what ``mts sim`` writes.
    """
    config = spec["config"]
    shape = tuple(config["grid"])
    warm_up()  # once per worker process; then a no-op
    sim = Simulation(config, value)
    scorer = ReadingScorer(spec["readings"]) if spec.get("readings") else None
    keep = spec["keep_trace"]
    lines = [dumps(header_record(config, mode="sim", target_table=value.config_hash))] if keep else None
    entropy, max_h, hits, cover, pi_names = [], [], [], [], {}
    end = None
    start, cpu_start = time.perf_counter(), time.thread_time()  # this thread's CPU: right in threads too
    for record in sim.records(until=None if scorer is None else lambda r: scorer.done):
        if record["type"] == "end":
            end = record
        else:
            if scorer is not None:
                scorer.add(record)
            entropy.append(record["entropy"])
            max_h.append(record["max_cell_entropy"])
            arg = record.get("argmax") or list(argmax_cell(np.asarray(record["posterior"])))
            hits.append(list(arg) == record["target"])
            cover.append({"searchers": record["searchers"], "target": record["target"]})
            pi_names[record["pi_name"]] = pi_names.get(record["pi_name"], 0) + 1
        if keep:
            lines.append(dumps(record))
    wall_s, cpu_s = time.perf_counter() - start, time.thread_time() - cpu_start
    cov = empirical_rho(cover, sensing_radius=config["sensing_radius"], shape=shape)
    pds = {s["pd"] for s in config["searchers"]}
    pfs = {s["pf"] for s in config["searchers"]}
    row = {
        "experiment": spec["experiment"], "scenario": spec["scenario"], "run": spec["run"],
        "searcher_policy": config["searcher_policy"], "target_policy": config["target_policy"],
        "pd": pds.pop() if len(pds) == 1 else None, "pf": pfs.pop() if len(pfs) == 1 else None,
        "m": len(config["searchers"]), "seed": config["seed"],
        "detected_at": end["detected_at"], "correct": end["correct"],
        "final_entropy": entropy[-1], "steps": end["steps"], "wall_s": wall_s,
        "cpu_s": cpu_s, "max_steps": config["max_steps"], "rho": cov["rho"], "mean_cells": cov["cells"],
        "mean_lambda": cov["lam"], "training_hash": value.config_hash,
        "monte_carlo": any(s.used_monte_carlo for s in sim.searchers.values()),
    }
    curve = {
        "experiment": spec["experiment"], "scenario": spec["scenario"], "run": spec["run"],
        "entropy": [round(x, 6) for x in entropy], "max_cell_entropy": [round(x, 6) for x in max_h],
        "hit": "".join("1" if h else "0" for h in hits),
        "pi_names": pi_names,  # how many steps the server predicted with each strategy
    }
    if scorer is not None:
        curve["readings"] = scorer.results()
    summary = None
    if keep:
        summary = {
            **{k: v for k, v in end.items() if k != "type"}, "wall_s": wall_s,
            "lookahead_expectation": "monte_carlo" if row["monte_carlo"] else "exact",
            "processes": [{"role": "sim", "id": None, "pid": os.getpid(), "exit_code": 0}],
            "messages": {"sent": 0, "received": 0, "dropped": 0, "rejected": 0, "late": 0},
        }
    return {"row": row, "curve": curve, "trace": lines, "summary": summary}


def _ignore_sigint() -> None:
    # Ctrl-C goes to the parent, which terminates the pool; a worker must not die half-way on its own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _star(args):
    fn, rest = args[0], args[1:]
    return fn(*rest)


def fan_out(fn: Callable, tasks: list[tuple], *, jobs: int, dask_address: str | None = None) -> Iterator:
    """``fn(*task)`` for every task, yielded as they finish (in any order).

    ``jobs == 1`` runs here; otherwise a pool of ``jobs`` *spawned* processes
    (never forked: docs/ARCHITECTURE.md, "Processes"), or the Dask cluster at
    ``dask_address``. Stopping the iteration (Ctrl-C, an error) terminates the
    pool / cancels the cluster's pending tasks.
    """
    if not tasks:
        return
    if dask_address:
        yield from _fan_out_dask(fn, tasks, dask_address)
    elif jobs == 1:
        for task in tasks:
            yield fn(*task)
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(processes=min(jobs, len(tasks)), initializer=_ignore_sigint) as pool:
            yield from pool.imap_unordered(_star, [(fn, *task) for task in tasks], chunksize=1)


def _fan_out_dask(fn: Callable, tasks: list[tuple], address: str) -> Iterator:
    try:
        from distributed import Client
    except ImportError:
        raise RunError("--dask needs the dask extra: pip install -e '.[dask]'") from None
    import concurrent.futures as cf

    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise RunError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    try:
        executor = client.get_executor(pure=False)
        futures = [executor.submit(fn, *task) for task in tasks]
        try:
            for future in cf.as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()
    finally:
        client.close()


# ---------------------------------------------------------------------------------------------
# The output folder.

def _drop_partial_line(path: Path) -> None:
    """Cut a file back to its last complete line (a crash may leave half a line)."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def _parse_row(raw: dict) -> dict:
    def opt(text, kind):
        return None if text == "" else kind(text)

    return {
        "experiment": raw["experiment"], "scenario": raw["scenario"], "run": int(raw["run"]),
        "searcher_policy": raw["searcher_policy"], "target_policy": raw["target_policy"],
        "pd": opt(raw["pd"], float), "pf": opt(raw["pf"], float), "m": int(raw["m"]), "seed": int(raw["seed"]),
        "detected_at": opt(raw["detected_at"], int),
        "correct": None if raw["correct"] == "" else raw["correct"] == "true",
        "final_entropy": float(raw["final_entropy"]), "steps": int(raw["steps"]), "wall_s": float(raw["wall_s"]),
        "cpu_s": float(raw["cpu_s"]), "max_steps": int(raw["max_steps"]), "rho": float(raw["rho"]),
        "mean_cells": float(raw["mean_cells"]),
        "mean_lambda": float(raw["mean_lambda"]), "training_hash": raw["training_hash"],
        "monte_carlo": raw["monte_carlo"] == "true",
    }


def _format_row(row: dict) -> str:
    def cell(value):
        if value is None:
            return ""
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, float):
            return repr(value)
        return str(value)

    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow([cell(row[c]) for c in CSV_COLUMNS])
    return buffer.getvalue()


class Store:
    """``results.csv``, ``curves.jsonl``, ``configs.json`` and traces of one campaign folder."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.results = self.out / "results.csv"
        self.curves_path = self.out / "curves.jsonl"
        self.configs_path = self.out / "configs.json"
        self._lock = open(self.out / ".campaign.lock", "w")  # noqa: SIM115 - held (locked) for the life of the store
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise RunError(f"another mts campaign is writing {self.out}; wait for it or use another --out") from None
        for path in (self.results, self.curves_path):
            _drop_partial_line(path)
        header = ",".join(CSV_COLUMNS) + "\n"
        if not self.results.exists() or self.results.stat().st_size == 0:
            self.results.write_text(header, encoding="utf-8")
        else:
            with open(self.results, encoding="utf-8") as handle:
                first = handle.readline()
            if first != header:
                raise RunError(f"{self.results} has other columns than this version writes; use a new --out folder")

    def close(self) -> None:
        self._lock.close()  # releases the lock

    def rows(self) -> dict[tuple[str, str, int], dict]:
        with open(self.results, encoding="utf-8", newline="") as handle:
            return {(r["experiment"], r["scenario"], r["run"]): r
                    for r in (_parse_row(raw) for raw in csv.DictReader(handle))}

    def curves(self) -> dict[tuple[str, str, int], dict]:
        out = {}
        if self.curves_path.exists():
            with open(self.curves_path, encoding="utf-8") as handle:
                for line in handle:
                    c = json.loads(line)
                    out[(c["experiment"], c["scenario"], c["run"])] = c  # the last line of a redone run wins
        return out

    def trace_dir(self, experiment: str, scenario: str, run: int) -> Path:
        return self.out / "traces" / experiment / scenario / f"run-{run:04d}"

    def record(self, result: dict) -> None:
        """Write one finished run: its trace (if kept), its curve line, and last its CSV row."""
        row = result["row"]
        if result["trace"] is not None:
            folder = self.trace_dir(row["experiment"], row["scenario"], row["run"])
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / "trace.jsonl.tmp"
            tmp.write_text("\n".join(result["trace"]) + "\n", encoding="utf-8")
            os.replace(tmp, folder / "trace.jsonl")
            write_json(folder / "summary.json", result["summary"])
        with open(self.curves_path, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(result["curve"], separators=(",", ":")) + "\n")
        with open(self.results, "a", encoding="utf-8") as handle:
            handle.write(_format_row(row))

    def load_configs(self) -> dict:
        if self.configs_path.exists():
            return json.loads(self.configs_path.read_text(encoding="utf-8"))
        return {"experiments": {}}

    def save_configs(self, data: dict) -> None:
        write_json(self.configs_path, data)


def _stored_config(config: dict) -> dict:
    return {k: v for k, v in config.items() if k != "seed"}


def _first_difference(a: dict, b: dict, prefix: str = "") -> str:
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            if isinstance(a.get(key), dict) and isinstance(b.get(key), dict):
                return _first_difference(a[key], b[key], f"{prefix}{key}.")
            return f"{prefix}{key}: {a.get(key)!r} there, {b.get(key)!r} now"
    return ""


def register(store: Store, experiments: list[Experiment], *, runs: dict[tuple[str, str], int], campaign_seed: int,
             keep_traces: bool) -> dict:
    """Check the folder's stored configs agree with these (resume safety) and record them."""
    data = store.load_configs()
    if data.get("campaign_seed", campaign_seed) != campaign_seed:
        raise RunError(f"{store.out} was run with --seed {data['campaign_seed']}, not {campaign_seed}; use a new --out")
    data["campaign_seed"] = campaign_seed
    data["seed_rule"] = ("run k of every scenario of experiment E: first 4 bytes (little endian) of "
                         "sha256('mts-campaign:<campaign seed>:<E>:<k>')")
    for exp in experiments:
        old = data["experiments"].get(exp.id, {}).get("scenarios", {})
        for sc in exp.scenarios:
            if sc.name in old and old[sc.name]["config"] != _stored_config(sc.config):
                diff = _first_difference(old[sc.name]["config"], _stored_config(sc.config))
                raise RunError(f"{store.out} holds {exp.id}/{sc.name} runs of another config ({diff}); "
                               "use a new --out folder")
        data["experiments"][exp.id] = {
            "title": exp.title, "claim": exp.claim, "runs": max(runs[exp.id, sc.name] for sc in exp.scenarios),
            "traces": exp.traces or keep_traces, "heatmap_steps": list(exp.heatmap_steps),
            "readings": [list(r) for r in exp.readings],
            "scenarios": {sc.name: {"label": sc.label, "runs": runs[exp.id, sc.name],
                                    "training_hash": training_hash(sc.config),
                                    "config": _stored_config(sc.config)} for sc in exp.scenarios},
        }
    store.save_configs(data)
    return data


@dataclass
class CampaignResult:
    out: Path
    done_before: int
    ran: int
    trained: int
    wall_s: float
    report: Path | None
    figures: list[Path]


def run_campaign(
    experiment_ids: list[str], *, out: Path, runs: int | None = None, jobs: int | None = None,
    overrides: Iterable[str] = (), extra: dict | None = None, campaign_seed: int = 0, keep_traces: bool = False,
    dask_address: str | None = None, experiments_dir: Path | None = None, progress: bool | None = None,
    figures: bool = True, log: Callable[[str], None] = lambda s: None,
) -> CampaignResult:
    """Run (or complete) the campaign of ``experiment_ids`` into ``out``, then write figures and the report.

    ``runs`` caps the runs per scenario (each scenario's own count is the
    default; E1 has 30, the paper one). ``jobs`` defaults to the core count.
    """
    from tqdm import tqdm

    start = time.monotonic()
    jobs = jobs or os.cpu_count() or 1
    experiments = [load_experiment(e, directory=experiments_dir, extra=extra, overrides=overrides)
                   for e in experiment_ids]
    counts = {(e.id, sc.name): min(sc.runs, runs) if runs else sc.runs for e in experiments for sc in e.scenarios}
    store = Store(out)
    try:
        register(store, experiments, runs=counts, campaign_seed=campaign_seed, keep_traces=keep_traces)
        done = store.rows()

        specs = []
        for exp in experiments:
            for sc in exp.scenarios:
                for k in range(counts[exp.id, sc.name]):
                    if (exp.id, sc.name, k) in done:
                        continue
                    cfg = dict(sc.config, seed=run_seed(exp.id, k, campaign_seed=campaign_seed))
                    specs.append({"experiment": exp.id, "scenario": sc.name, "run": k, "config": cfg,
                                  "keep_trace": exp.traces or keep_traces, "readings": list(exp.readings)})
        # The costly runs first (the lookahead, the longest limits), so the workers finish together.
        specs.sort(key=lambda sp: (sp["config"]["searcher_policy"] != "lookahead", -sp["config"]["max_steps"]))
        log(f"{len(done)} runs already in {store.results}, {len(specs)} to run on "
            f"{'the Dask cluster at ' + dask_address if dask_address else f'{jobs} process(es)'}")

        # Phase 1, once per distinct training config, before any run.
        needed = {}
        for spec in specs:
            needed.setdefault(training_hash(spec["config"]), spec["config"])
        values: dict[str, TargetValue] = {}
        to_train = []
        for key, cfg in needed.items():
            path = cache_dir() / f"{key}.npz"
            if path.exists():
                values[key] = load_table(path)
            else:
                to_train.append((cfg,))
        if to_train:
            log(f"training {len(to_train)} target value table(s) (Phase 1), cached in {cache_dir()}")
            bar = tqdm(total=len(to_train), desc="Phase 1", unit="table", disable=None if progress is None else not progress)
            with bar, contextlib.closing(fan_out(train_table, to_train, jobs=jobs, dask_address=dask_address)) as results:
                for value in results:
                    values[value.config_hash] = value
                    _cache(value)
                    bar.update(1)

        # Runs of the very same config, seed and readings (a scenario that is another's cell, such as E5's team
        # m = 3, p_f = 0.3 and its pair proposed / learned) are simulated once and recorded under each name.
        groups: dict[str, list[dict]] = {}
        for spec in specs:
            groups.setdefault(json.dumps([spec["config"], spec["readings"], spec["keep_trace"]], sort_keys=True),
                              []).append(spec)
        same = {(g[0]["experiment"], g[0]["scenario"], g[0]["run"]): g for g in groups.values()}  # by the run done
        if len(same) < len(specs):
            log(f"{len(specs) - len(same)} run(s) share another's config and seed: simulated once, recorded twice")
        ran = 0
        if specs:
            bar = tqdm(total=len(specs), desc="runs", unit="run", disable=None if progress is None else not progress,
                       smoothing=0.05)
            tasks = [(group[0], values[training_hash(group[0]["config"])]) for group in same.values()]
            with bar, contextlib.closing(fan_out(execute_run, tasks, jobs=jobs, dask_address=dask_address)) as results:
                for result in results:
                    r = result["row"]
                    for spec in same[r["experiment"], r["scenario"], r["run"]]:
                        store.record(_renamed(result, spec))
                        ran += 1
                        bar.update(1)
                    bar.set_postfix_str(f"{r['experiment']}/{r['scenario']}#{r['run']}", refresh=False)

        report_path, pngs = None, []
        if figures:
            report_path, pngs = write_outputs(store, wall_s=time.monotonic() - start)
        return CampaignResult(out=store.out, done_before=len(done), ran=ran, trained=len(to_train),
                              wall_s=time.monotonic() - start, report=report_path, figures=pngs)
    finally:
        store.close()


def _renamed(result: dict, spec: dict) -> dict:
    """``result`` recorded as the run of ``spec`` (same config and seed, another scenario name)."""
    names = {k: spec[k] for k in ("experiment", "scenario", "run")}
    return {**result, "row": {**result["row"], **names}, "curve": {**result["curve"], **names}}


def _cache(value: TargetValue) -> None:
    """Keep a table trained elsewhere (a Dask worker) in this machine's cache too."""
    path = cache_dir() / f"{value.config_hash}.npz"
    if path.exists():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    save_table(value, tmp)
    os.replace(tmp, path)

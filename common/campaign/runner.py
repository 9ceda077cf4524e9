"""``mts campaign``: the paper's experiments (docs/experiments.md, "Running a campaign") as resumable Monte Carlo runs.

This is an edge module (it starts processes and writes through :class:`common.campaign.store.Store`): the
experiments are read by :mod:`common.campaign.experiment`, the statistics are in
:mod:`common.campaign.statistics`, the claims in :mod:`common.campaign.claims`, the figures in
:mod:`common.campaign.figures`, the report text in :mod:`common.campaign.report`.

- Phase 1 tables are trained once per distinct training config (in parallel,
  before any run), cached by config hash (:func:`common.runtime.tables.target_value`),
  and handed to every run of that config.
- Runs are spread over ``jobs`` spawned worker processes (or a Dask cluster);
  workers compute and return, only this process writes (:mod:`common.campaign.store`).
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.campaign.experiment import Experiment, load_experiment, run_seed
from common.campaign.report import write_outputs
from common.campaign.store import Store, register
from common.contract.trace import dumps
from common.errors import RunError
from common.model.detection import argmax_cell, empirical_rho
from common.model.readings import ReadingScorer
from common.model.records import header_record
from common.model.sim import Simulation
from common.model.target_learning import TargetValue, training_hash
from common.runtime.tables import cache_dir, load_table, save_table, target_value
from common.runtime.warmup import warm_up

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
    start = time.monotonic()
    jobs = jobs or os.cpu_count() or 1
    experiments = [load_experiment(e, directory=experiments_dir, extra=extra, overrides=overrides)
                   for e in experiment_ids]
    counts = {(e.id, sc.name): min(sc.runs, runs) if runs else sc.runs for e in experiments for sc in e.scenarios}
    store = Store(out)
    try:
        register(store, experiments, runs=counts, campaign_seed=campaign_seed, keep_traces=keep_traces)
        done = store.rows()
        specs = _specs(experiments, counts=counts, done=done, campaign_seed=campaign_seed, keep_traces=keep_traces)
        log(f"{len(done)} runs already in {store.results}, {len(specs)} to run on "
            f"{'the Dask cluster at ' + dask_address if dask_address else f'{jobs} process(es)'}")
        values, trained = _tables(specs, jobs=jobs, dask_address=dask_address, progress=progress, log=log)
        ran = _run_all(specs, values, store, jobs=jobs, dask_address=dask_address, progress=progress, log=log)
        report_path, pngs = None, []
        if figures:
            report_path, pngs = write_outputs(store, wall_s=time.monotonic() - start)
        return CampaignResult(out=store.out, done_before=len(done), ran=ran, trained=trained,
                              wall_s=time.monotonic() - start, report=report_path, figures=pngs)
    finally:
        store.close()


def _specs(experiments: list[Experiment], *, counts: dict[tuple[str, str], int], done: dict, campaign_seed: int,
           keep_traces: bool) -> list[dict]:
    """The runs still to do (not in ``done``), each a spec for :func:`execute_run`, the costly ones first."""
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
    return specs


def _tables(specs: list[dict], *, jobs: int, dask_address: str | None, progress: bool | None,
            log: Callable[[str], None]) -> tuple[dict[str, TargetValue], int]:
    """Phase 1, once per distinct training config of ``specs``, before any run: the tables by training hash
    (from the cache, or trained on the workers and cached), and how many were trained."""
    from tqdm import tqdm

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
    return values, len(to_train)


def _run_all(specs: list[dict], values: dict[str, TargetValue], store: Store, *, jobs: int,
             dask_address: str | None, progress: bool | None, log: Callable[[str], None]) -> int:
    """Every run of ``specs`` on the workers, each recorded in ``store`` as it finishes; how many were recorded."""
    from tqdm import tqdm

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
    return ran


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

"""``mts bench``: the performance suite (docs/performance.md), one fresh process per row.

Rows, each measured in its own child process (``python -m common.cli.bench
--row NAME``) so that its peak RSS is its own:

- ``sim-RxC-mM``: the in-process model (:class:`common.model.sim.Simulation`) writing
  its trace like ``mts sim``, for 10x10 m=3 (E1) up to 128x128 m=32.
  ``ms_per_step`` is the wall time of the steps (trace writing included, start-up
  and compilation excluded: ``summary.json``'s ``wall_s`` per step), next to the
  CPU time per step (on a shared machine the gap is contention), the time of the
  searchers' decisions per searcher and per step, and of the trace writing.
- ``phase1-10x10``: Phase 1 (``train_target_value``) on the E1 defaults.
- ``run-10x10-m3``: ``mts run --no-record`` (N + 2 OS processes; the sim rows do not record either) on E1, its
  ``summary.json`` and the roles' stats read back: the overhead ratio over the sim row, the CPU
  time per step of all the roles together (every thread, from the first step: above the wall
  time when processes work in parallel, near twice it when two cores are full), the
  decision time per searcher over processes (wall, and the CPU time of the deciding thread: their
  gap is the wait for a CPU), and the messages and payload bytes sent per step (a publication
  counts once, however many processes receive it).
- ``floor-10x10-m3``: the protocol floor (:mod:`common.cli.bench_floor`): the run row's
  messages between N + 2 bare processes over the same zenoh sessions, with the sim row's model
  and trace times spent as CPU busy loops and nothing else (no validation, bookkeeping or model).
  ``mts run`` sends the same messages through the same layer and does more, so the row is a lower
  bound for it and its ratio over the sim row the best ``mts run``'s could be on this machine;
  ``mts run`` minus the floor is what the roles' own work adds. It takes the sim row's times
  from the same round (or measures the sim row itself when that row is not asked for).

With ``--repeat N`` every row is measured N times, in rounds over all the rows (so that a
drift of a shared machine's speed hits every row alike), and the table and JSON give each
row's median run, with every run's ``ms_per_step`` in ``ms_per_step_runs``; the run/sim
ratio is that of the medians.

Every row runs the scenario's defaults with ``alpha = 1e-6`` so that no run stops
at a detection and the step counts are the ones asked for; the big grids train
their (cached) Phase 1 table on 2 short episodes, since only the step cost is
measured there.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common.errors import ConfigError, MtsError, RunError

NO_DETECTION = "alpha=1e-6"
SHORT_PHASE1 = ("training.episodes=2", "training.steps=4")

# name -> (mode, grid side, searchers, steps, quick steps, extra overrides)
ROWS: dict[str, tuple[str, int, int, int, int, tuple[str, ...]]] = {
    "sim-10x10-m3": ("sim", 10, 3, 300, 100, ()),
    "sim-32x32-m8": ("sim", 32, 8, 100, 30, SHORT_PHASE1),
    "sim-64x64-m16": ("sim", 64, 16, 50, 15, SHORT_PHASE1),
    "sim-128x128-m32": ("sim", 128, 32, 30, 8, SHORT_PHASE1),
    "phase1-10x10": ("phase1", 10, 3, 0, 0, ()),
    "run-10x10-m3": ("run", 10, 3, 300, 100, ()),
    "floor-10x10-m3": ("floor", 10, 3, 300, 100, ()),
}
FLOOR_WORK = ("model_ms_per_step", "decision_ms_per_step", "decision_ms_per_searcher", "trace_ms_per_step")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="the performance suite", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer steps per row (about a minute in all)")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as a JSON list")
    parser.add_argument("--only", metavar="ROW", action="append", default=[],
                        help=f"run only this row (repeatable): {', '.join(ROWS)}")
    parser.add_argument("--steps", type=int, default=None, help="override every row's step count")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="measure every row N times, in rounds over all rows, and report each row's median "
                             "run (for a shared machine whose speed drifts; default 1)")
    parser.set_defaults(handler=main)


def _overrides(name: str, steps: int) -> list[str]:
    _, side, searchers, _, _, extra = ROWS[name]
    return [f"grid=[{side},{side}]", f"searchers.count={searchers}", f"max_steps={steps}", NO_DETECTION, *extra]


def _peak_rss_mb(who: int = resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0  # Linux reports KiB


def _measure_sim(name: str, steps: int) -> dict:
    from common.contract import configfile
    from common.contract.trace import TraceWriter
    from common.model.records import header_record
    from common.model.sim import Simulation
    from common.runtime.tables import target_value
    from common.runtime.warmup import warm_up

    config = configfile.load(None, overrides=_overrides(name, steps))
    value = target_value(config, quiet=True)
    warm_up()  # compiles / loads the kernels
    sim = Simulation(config, value)
    decide = {"s": 0.0}
    for searcher in sim.searchers.values():
        def timed(others, _propose=searcher.propose):
            start = time.perf_counter()
            try:
                return _propose(others)
            finally:
                decide["s"] += time.perf_counter() - start
        searcher.propose = timed
    trace_s = 0.0
    done = 0
    with tempfile.TemporaryDirectory(prefix="mts-bench-") as tmp, TraceWriter(Path(tmp) / "trace.jsonl") as trace:
        trace.write(header_record(config, mode="sim", target_table=value.config_hash))
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for record in sim.records():
            t0 = time.perf_counter()
            trace.write(record)
            trace_s += time.perf_counter() - t0
            done += record["type"] == "step"
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    m = len(sim.searchers)
    return {
        "ms_per_step": 1e3 * wall / done,
        "cpu_ms_per_step": 1e3 * cpu / done,
        "model_ms_per_step": 1e3 * (wall - trace_s) / done,
        "trace_ms_per_step": 1e3 * trace_s / done,
        "decision_ms_per_step": 1e3 * decide["s"] / done,
        "decision_ms_per_searcher": 1e3 * decide["s"] / (done * m),
        "steps": done,
        "peak_rss_mb": _peak_rss_mb(),
    }


def _measure_phase1() -> dict:
    from common.contract import configfile
    from common.model.target_learning import train_target_value
    from common.runtime.warmup import warm_up

    config = configfile.load(None)
    warm_up()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    train_target_value(config)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    steps = config["training"]["episodes"] * config["training"]["steps"]
    return {
        "phase1_s": wall, "phase1_cpu_s": cpu, "steps": steps, "ms_per_step": 1e3 * wall / steps,
        "cpu_ms_per_step": 1e3 * cpu / steps, "peak_rss_mb": _peak_rss_mb(),
    }


def _measure_run(name: str, steps: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="mts-bench-run-") as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "common.cli", "run", "--no-record", "--quiet", "--out", str(out), "--seed", "0"]
        for assignment in _overrides(name, steps):
            command += ["--set", assignment]
        proc = subprocess.run(command, capture_output=True, text=True, check=False)
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)  # for the largest process's peak RSS
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise RunError(f"mts run exited with {proc.returncode}: {last}")
        try:
            summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
            wall_s, done = float(summary["wall_s"]), int(summary["steps"])
            messages = summary["messages"]
            roles = [json.loads(path.read_text(encoding="utf-8")) for path in sorted((out / "logs").glob("*.stats.json"))]
            step_cpu_s = sum(float(r["step_cpu_s"] or 0.0) for r in roles)
            searchers = [r for r in roles if r.get("role") == "searcher"]
            decision_s = sum(float(s["decision_s"]) for s in searchers)
            decision_cpu_s = sum(float(s["decision_cpu_s"]) for s in searchers)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise RunError(f"mts run left no usable summary.json or role stats in {out}: {exc}") from None
    m = max(len(searchers), 1)
    return {
        "ms_per_step": 1e3 * wall_s / done,
        "cpu_ms_per_step": 1e3 * step_cpu_s / done,  # every role's CPU (all its threads) during the steps
        # model.propose in the searcher processes, as the sim rows time it (wall, and that thread's CPU)
        "decision_ms_per_step": 1e3 * decision_s / done,
        "decision_ms_per_searcher": 1e3 * decision_s / (done * m),
        "decision_cpu_ms_per_searcher": 1e3 * decision_cpu_s / (done * m),
        "messages_per_step": messages["sent"] / done,  # a publication counts once, however many receive it
        "bytes_per_step": messages["bytes_sent"] / done,
        "steps": done,
        "processes": len(summary.get("processes", [])),
        "peak_rss_mb": usage.ru_maxrss / 1024.0,  # the largest process of the run
    }


def _measure_floor(name: str, steps: int, work: dict | None) -> dict:
    from common.cli import bench_floor
    from common.contract import configfile

    if work is None:
        work = _measure_sim("sim-10x10-m3", steps)
    work = {key: float(work[key]) for key in FLOOR_WORK}
    config = configfile.load(None, overrides=_overrides(name, steps))
    row = bench_floor.measure(config=config, steps=steps, work=work)
    return {**row, "peak_rss_mb": _peak_rss_mb(resource.RUSAGE_CHILDREN)}  # the largest of its processes


def measure_row(name: str, *, quick: bool, steps: int | None = None, work: dict | None = None) -> dict:
    """Measure one row in this process (the child side of :func:`main`); ``work``: the sim
    row's times for the floor row (None: it measures them)."""
    if name not in ROWS:
        raise ConfigError(f"unknown bench row {name!r}: expected one of {', '.join(ROWS)}")
    mode, side, searchers, full, short, _ = ROWS[name]
    n = steps if steps is not None else (short if quick else full)
    if mode == "sim":
        result = _measure_sim(name, n)
    elif mode == "phase1":
        result = _measure_phase1()
    elif mode == "floor":
        result = _measure_floor(name, n, work)
    else:
        result = _measure_run(name, n)
    # the JSON contract (docs/ARCHITECTURE.md, "Command line") knows two modes: in process (sim) or as
    # processes over zenoh (run, floor)
    return {"name": name, "mode": "run" if mode in ("run", "floor") else "sim", "grid": [side, side],
            "searchers": searchers, **result}


def run_available() -> tuple[bool, str]:
    from common import cli

    if "run" in cli.COMMANDS:
        return True, ""
    return False, "`mts run` is not registered in common.cli.COMMANDS (not built yet)"


def _child(name: str, *, quick: bool, steps: int | None, work: dict | None = None) -> dict:
    command = [sys.executable, "-m", "common.cli.bench", "--row", name]
    if quick:
        command.append("--quick")
    if steps is not None:
        command += ["--steps", str(steps)]
    if work is not None:
        command += ["--work", json.dumps({key: work[key] for key in FLOOR_WORK})]
    proc = subprocess.run(command, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RunError(f"bench row {name} failed (exit {proc.returncode}): {last}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _median_run(measured: list[dict]) -> dict:
    """The median run of a row by ``ms_per_step`` (the lower one of the middle two), with every
    run's ``ms_per_step`` in ``ms_per_step_runs`` when there are several."""
    ordered = sorted(measured, key=lambda r: r["ms_per_step"])
    row = dict(ordered[(len(ordered) - 1) // 2])
    if len(ordered) > 1:
        row["ms_per_step_runs"] = [r["ms_per_step"] for r in ordered]
    return row


def _table(rows: list[dict]) -> str:
    head = ("row", "mode", "grid", "m", "steps", "ms/step", "cpu ms/step", "decide ms/searcher", "msgs/step",
            "kB/step", "RSS MB")
    lines = []
    for r in rows:
        if r["name"].startswith("phase1"):
            decide = f"Phase 1 {r['phase1_s']:.2f} s"
        else:
            decide = f"{r['decision_ms_per_searcher']:.3f}" if "decision_ms_per_searcher" in r else "-"
        lines.append((
            r["name"], r["mode"], "x".join(map(str, r["grid"])), str(r["searchers"]), str(r["steps"]),
            f"{r['ms_per_step']:.2f}" + (f" ({r['ms_per_step_runs'][0]:.2f}-{r['ms_per_step_runs'][-1]:.2f})"
                                         if "ms_per_step_runs" in r else ""),
            f"{r['cpu_ms_per_step']:.2f}", decide,
            f"{r['messages_per_step']:.1f}" if "messages_per_step" in r else "-",
            f"{r['bytes_per_step'] / 1e3:.2f}" if "bytes_per_step" in r else "-", f"{r['peak_rss_mb']:.0f}",
        ))
    widths = [max(len(x) for x in col) for col in zip(head, *lines)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*x) for x in lines])


def main(args: argparse.Namespace) -> int:
    from common.contract.rundir import write_json

    names = args.only or list(ROWS)
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        raise ConfigError(f"unknown bench row {unknown[0]!r}: expected one of {', '.join(ROWS)}")
    if args.steps is not None and args.steps < 1:
        raise ConfigError(f"invalid --steps {args.steps}: must be an integer >= 1")
    repeat = args.repeat
    if repeat < 1:
        raise ConfigError(f"invalid --repeat {repeat}: must be an integer >= 1")
    notes = []
    if any(ROWS[n][0] == "run" for n in names):
        ok, why = run_available()
        if not ok:
            names = [n for n in names if ROWS[n][0] != "run"]
            notes.append(f"run row skipped: {why}")
    # the floor spends the E1 sim row's times of the same round: measure that row first
    names = sorted(names, key=lambda n: ROWS[n][0] == "floor")
    runs: dict[str, list[dict]] = {name: [] for name in names}
    start = time.monotonic()
    total = len(names) * repeat
    for k in range(total):  # rounds over all rows: a drift of the machine's speed hits every row alike
        name = names[k % len(names)]
        sys.stderr.write(f"mts bench [{k + 1}/{total}] {name} ...")
        sys.stderr.flush()
        sim = runs.get("sim-10x10-m3")
        work = sim[-1] if ROWS[name][0] == "floor" and sim else None
        runs[name].append(_child(name, quick=args.quick, steps=args.steps, work=work))
        sys.stderr.write(f" done ({time.monotonic() - start:.0f} s so far)\n")
    rows = [_median_run(runs[name]) for name in names]
    by_name = {r["name"]: r for r in rows}
    if "run-10x10-m3" in by_name and "sim-10x10-m3" in by_name:
        run, sim = by_name["run-10x10-m3"], by_name["sim-10x10-m3"]
        ratio = run["ms_per_step"] / sim["ms_per_step"]
        run["overhead_vs_sim"] = ratio
        notes.append(f"mts run / mts sim (E1, ms per step): {ratio:.2f}; the run's extra "
                     f"{run['ms_per_step'] - sim['ms_per_step']:.2f} ms per step goes to its "
                     f"{run['messages_per_step']:.1f} messages and their hand-overs between processes (its decisions: "
                     f"{run['decision_ms_per_searcher']:.3f} ms per searcher, of which "
                     f"{run['decision_cpu_ms_per_searcher']:.3f} ms on a CPU); its processes kept "
                     f"{run['cpu_ms_per_step'] / (run['ms_per_step'] * (os.cpu_count() or 1)):.0%} of the "
                     f"{os.cpu_count()} CPUs busy")
    if "floor-10x10-m3" in by_name and "sim-10x10-m3" in by_name:
        floor, sim = by_name["floor-10x10-m3"], by_name["sim-10x10-m3"]
        floor["overhead_vs_sim"] = floor["ms_per_step"] / sim["ms_per_step"]
        text = (f"protocol floor / mts sim (E1): {floor['overhead_vs_sim']:.2f}, the lowest mts run's ratio can be "
                f"on this machine ({floor['ms_per_step']:.2f} ms per step for the same "
                f"{floor['messages_per_step']:.1f} messages with the sim's work as busy loops and nothing else)")
        if "run-10x10-m3" in by_name:
            text += (f"; mts run adds {by_name['run-10x10-m3']['ms_per_step'] - floor['ms_per_step']:.2f} ms per "
                     f"step to it (validation, bookkeeping, the real model in processes)")
        notes.append(text)
    print(_table(rows))
    for note in notes:
        print(note)
    print(f"({os.cpu_count()} CPUs; ms/step is wall time, cpu ms/step the CPU time of the row's processes, for "
          f"mts run all of them together: in a sim row their gap is contention)")
    if args.json:
        write_json(Path(args.json), rows)
    return 0


def _child_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m common.cli.bench", description="measure one bench row")
    parser.add_argument("--row", required=True)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--work", default=None, help="the sim row's times for the floor row (JSON)")
    args = parser.parse_args(argv)
    try:
        row = measure_row(args.row, quick=args.quick, steps=args.steps,
                          work=json.loads(args.work) if args.work else None)
    except MtsError as exc:
        print(f"mts bench --row {args.row}: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(_child_main())

"""``mts bench``: the performance suite (docs/performance.md), one fresh process per row.

Rows, each measured in its own child process (``python -m common.cli.bench
--row NAME``) so that its peak RSS is its own:

- ``sim-RxC-mM``: the in-process model (:class:`common.model.sim.Simulation`) writing
  its trace like ``mts sim``, for 10x10 m=3 (E1) up to 256x256 m=64.
  ``ms_per_step`` is the wall time of the steps (trace writing included, start-up
  and compilation excluded: ``summary.json``'s ``wall_s`` per step), next to the
  CPU time per step (on a shared machine the gap is contention), the time of the
  searchers' decisions per searcher and per step, and of the trace writing.
- ``phase1-10x10``: Phase 1 (``train_target_value``) on the E1 defaults.
- ``env-RxC-mM``: the PettingZoo env (:mod:`mts.env`) on the grid and team of ``sim-RxC-mM``, stepped with
  uniformly random feasible actions (drawn outside the timed ``env.step``): ``ms_per_step`` is the time of
  ``env.step`` (the model's step and the observations), against the sim row's (whose steps include the
  paper's decisions and the trace) and against the sim row's without its decisions.
- ``protocol-10x10-m3``: what the policy protocol adds per decision (docs/policies.md): a trivial plug-in
  (:class:`TrivialPolicy`, it stays) decided through :class:`common.model.agents.SearcherModel`
  (``begin_step``, ``propose``, ``commit``) against its ``decide`` called alone, per decision.
- ``run-RxC-mM``: ``mts run --no-record`` (m + 2 OS processes; the sim rows do not record either) on
  the grid and team of the sim row ``sim-RxC-mM``, its ``summary.json`` and the roles' stats read
  back: the overhead ratio over that sim row, the CPU time per step of all the roles together (every
  thread, from the first step: above the wall time when processes work in parallel, near twice it
  when two cores are full), the decision time per searcher over processes (wall, and the CPU time of
  the deciding thread: their gap is the wait for a CPU), the messages and payload bytes sent per step
  (a publication counts once, however many processes receive it), the messages and payload kB each
  searcher process took in per step (the mean over them of ``messages.received`` and
  ``bytes_received`` per step), and the start-up (``summary.json``'s ``startup_s``: launch to the
  first step).
- ``floor-RxC-mM``: the protocol floor (:mod:`common.cli.bench_floor`): the run row's
  messages of protocol v2 between m + 2 bare processes over the same zenoh sessions (the searchers
  stay at their start positions), with the sim row's model and trace times spent as CPU busy loops
  and nothing else (no validation, bookkeeping or model). ``mts run`` sends the same messages
  through the same layer and does more, so the row is a lower bound for it and its ratio over the
  sim row the best ``mts run``'s could be on this machine; ``mts run`` minus the floor is what the
  roles' own work adds. It takes the times of the sim row ``sim-RxC-mM`` from the same round (or
  measures that sim row itself when it is not asked for).
- ``checked-RxC-mM``: the checked floor (:mod:`common.cli.bench_floor`, ``--checked``): the floor row
  whose processes decode and validate every message they take in exactly as the roles do. Its ratio
  over the floor row is what the protocol's strict validation costs here; it is a lower bound for
  ``mts run`` as well.

Every run and floor row gets ``overhead_vs_sim`` (its ms per step over its sim row's), a run or
checked row ``overhead_vs_floor`` where its floor row was measured too, and a run row
``overhead_vs_checked`` where its checked row was. ``sim-256x256-m64`` and
``run-256x256-m64`` are left out with ``--quick``. ``--png FILE`` (or ``--json FILE``, beside it)
draws the rows (:mod:`common.cli.bench_plot`).

With ``--repeat N`` every row is measured N times, in rounds over all the rows (so that a
drift of a shared machine's speed hits every row alike), and the table and JSON give each
row's median run, with every run's ``ms_per_step`` in ``ms_per_step_runs``; the run/sim
ratio is that of the medians.

Every row runs the scenario's defaults with ``alpha = 1e-6`` so that no run stops
at a detection and the step counts are the ones asked for; the big grids train
their (cached) Phase 1 table on 2 short episodes, since only the step cost is
measured there, and their runs wait up to 3 minutes for the m + 2 processes to join.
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
# m + 2 processes start at once on the machine's cores: give the big runs' joins time (start-up only)
SLOW_START = ("network.join_timeout_ms=180000",)

# name -> (mode, grid side, searchers, steps, quick steps, extra overrides); a run row next to its sim row
ROWS: dict[str, tuple[str, int, int, int, int, tuple[str, ...]]] = {
    "sim-10x10-m3": ("sim", 10, 3, 300, 100, ()),
    "run-10x10-m3": ("run", 10, 3, 300, 100, ()),
    "floor-10x10-m3": ("floor", 10, 3, 300, 100, ()),
    "checked-10x10-m3": ("checked", 10, 3, 300, 100, ()),
    "sim-32x32-m8": ("sim", 32, 8, 100, 30, SHORT_PHASE1),
    "run-32x32-m8": ("run", 32, 8, 100, 30, (*SHORT_PHASE1, *SLOW_START)),
    "sim-64x64-m16": ("sim", 64, 16, 50, 15, SHORT_PHASE1),
    "run-64x64-m16": ("run", 64, 16, 50, 15, (*SHORT_PHASE1, *SLOW_START)),
    "sim-128x128-m32": ("sim", 128, 32, 30, 8, SHORT_PHASE1),
    "run-128x128-m32": ("run", 128, 32, 30, 8, (*SHORT_PHASE1, *SLOW_START)),
    "floor-128x128-m32": ("floor", 128, 32, 30, 8, SHORT_PHASE1),
    "sim-256x256-m64": ("sim", 256, 64, 20, 5, SHORT_PHASE1),  # not in --quick (FULL_ONLY)
    "run-256x256-m64": ("run", 256, 64, 20, 5, (*SHORT_PHASE1, *SLOW_START)),
    "phase1-10x10": ("phase1", 10, 3, 0, 0, ()),
    "env-10x10-m3": ("env", 10, 3, 300, 100, ()),
    "env-64x64-m16": ("env", 64, 16, 50, 15, SHORT_PHASE1),
    "protocol-10x10-m3": ("protocol", 10, 3, 20000, 5000, ()),
}
FULL_ONLY = ("sim-256x256-m64", "run-256x256-m64")  # skipped with --quick (66 processes for the run row)
FLOOR_MODES = ("floor", "checked")  # rows that spend their sim row's times (measured after it)
FLOOR_WORK = ("model_ms_per_step", "decision_ms_per_step", "decision_ms_per_searcher", "trace_ms_per_step")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="the performance suite", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help=f"fewer steps per row, without {' and '.join(FULL_ONLY)}")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as a JSON list (and their figure beside "
                                                         "it, FILE with .png, unless --png says where)")
    parser.add_argument("--png", metavar="FILE", help="draw the rows (ms per step and messages taken in per searcher "
                                                      "against m) into this PNG file")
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


def sim_row_of(name: str, mode: str = "sim") -> str:
    """The row of ``mode`` of the same grid and team as ``name`` (``run-32x32-m8`` -> ``sim-32x32-m8``)."""
    return f"{mode}-{name.split('-', 1)[1]}"


def _per_searcher(roles: list[dict], steps: int) -> dict:
    """What the searcher processes took in per step, the mean over them (``messages.received`` and
    ``messages.bytes_received`` of their stats; kB = 1000 bytes)."""
    searchers = [r for r in roles if r.get("role") == "searcher"]
    m, steps = max(len(searchers), 1), max(steps, 1)
    return {
        "received_per_searcher_per_step": sum(int(r["messages"]["received"]) for r in searchers) / (m * steps),
        "kb_received_per_searcher_per_step": sum(int(r["messages"]["bytes_received"]) for r in searchers)
        / (m * steps) / 1e3,
    }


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


def _measure_env(name: str, steps: int) -> dict:
    import numpy as np

    from common.runtime.warmup import warm_up
    from mts.env import parallel_env

    env = parallel_env(config=_config(name, steps))
    warm_up()
    observations, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    wall = cpu = 0.0
    done = 0
    while env.agents:
        actions = {a: int(rng.choice(np.flatnonzero(observations[a]["action_mask"]))) for a in env.agents}
        wall0, cpu0 = time.perf_counter(), time.process_time()
        observations, *_ = env.step(actions)
        wall, cpu = wall + time.perf_counter() - wall0, cpu + time.process_time() - cpu0
        done += 1
    return {"ms_per_step": 1e3 * wall / done, "cpu_ms_per_step": 1e3 * cpu / done, "steps": done,
            "peak_rss_mb": _peak_rss_mb()}


class TrivialPolicy:
    """The ``protocol-10x10-m3`` row's plug-in: it stays (the protocol's cost, and nothing else)."""

    def __init__(self, *, config: dict, searcher_id: int):
        pass

    def decide(self, view, rng):
        return view.position


def _measure_protocol(name: str, decisions: int) -> dict:
    import numpy as np

    from common.model.agents import SearcherModel
    from common.model.protocol import SearcherView

    config = _config(name, 10, f'searcher_policy="{__name__}:TrivialPolicy"')
    model = SearcherModel(config=config, searcher_id=1, policy_rng=np.random.default_rng(0),
                          sensor_rng=np.random.default_rng(1))
    prior, pi = np.full((9, 9), 0.5), np.full((3, 3), 1 / 9)
    others = {0: (0, 1), 2: (0, 8)}
    position, origin = model.position, (0, 1)
    view = SearcherView(position, ((0, 4), (0, 5), (0, 6), (1, 4), (1, 5), (1, 6)), prior, origin, pi, others)
    policy, rng = model.impl, model.policy_rng
    wall0 = time.perf_counter()
    for _ in range(decisions):
        model.begin_step(prior=prior, pi=pi, others_prev=others, origin=origin)
        model.commit(model.propose(others))
    through = time.perf_counter() - wall0
    wall0 = time.perf_counter()
    for _ in range(decisions):
        policy.decide(view, rng)
    alone = time.perf_counter() - wall0
    return {"ms_per_step": 1e3 * through / decisions, "cpu_ms_per_step": 1e3 * through / decisions,
            "decide_alone_ms": 1e3 * alone / decisions, "protocol_ms_per_decision": 1e3 * (through - alone) / decisions,
            "steps": decisions, "peak_rss_mb": _peak_rss_mb()}


def _config(name: str, steps: int, *extra: str) -> dict:
    from common.contract import configfile

    return configfile.load(None, overrides=[*_overrides(name, steps), *extra])


def _measure_run(name: str, steps: int) -> dict:
    from common.cli.bench_floor import Plan
    from common.contract import configfile

    assignments = _overrides(name, steps)
    with tempfile.TemporaryDirectory(prefix="mts-bench-run-") as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "common.cli", "run", "--no-record", "--quiet", "--out", str(out), "--seed", "0"]
        for assignment in assignments:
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
            startup_s = summary.get("startup_s")
            roles = [json.loads(path.read_text(encoding="utf-8")) for path in sorted((out / "logs").glob("*.stats.json"))]
            step_cpu_s = sum(float(r["step_cpu_s"] or 0.0) for r in roles)
            searchers = [r for r in roles if r.get("role") == "searcher"]
            decision_s = sum(float(s["decision_s"]) for s in searchers)
            decision_cpu_s = sum(float(s["decision_cpu_s"]) for s in searchers)
            received = _per_searcher(roles, done)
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
        **received,
        # the mean send_to at the start positions (the goal of the messages a searcher takes: 3 + this)
        "neighbours_per_searcher": Plan(configfile.load(None, overrides=assignments)).mean_neighbours(),
        "startup_s": None if startup_s is None else float(startup_s),  # launch to the first step
        "steps": done,
        "processes": len(summary.get("processes", [])),
        "peak_rss_mb": usage.ru_maxrss / 1024.0,  # the largest process of the run
    }


def _measure_floor(name: str, steps: int, work: dict | None, *, checked: bool = False) -> dict:
    from common.cli import bench_floor
    from common.contract import configfile

    if work is None:  # the sim row of the same grid and team, measured here
        work = _measure_sim(sim_row_of(name), steps)
    work = {key: float(work[key]) for key in FLOOR_WORK}
    config = configfile.load(None, overrides=_overrides(name, steps))
    row = bench_floor.measure(config=config, steps=steps, work=work, checked=checked)
    return {**row, "peak_rss_mb": _peak_rss_mb(resource.RUSAGE_CHILDREN)}  # the largest of its processes


def measure_row(name: str, *, quick: bool, steps: int | None = None, work: dict | None = None) -> dict:
    """Measure one row in this process (the child side of :func:`main`); ``work``: the times of the
    floor row's sim row (:func:`sim_row_of`; None: it measures them)."""
    if name not in ROWS:
        raise ConfigError(f"unknown bench row {name!r}: expected one of {', '.join(ROWS)}")
    mode, side, searchers, full, short, _ = ROWS[name]
    n = steps if steps is not None else (short if quick else full)
    if mode == "sim":
        result = _measure_sim(name, n)
    elif mode == "phase1":
        result = _measure_phase1()
    elif mode in FLOOR_MODES:
        result = _measure_floor(name, n, work, checked=mode == "checked")
    elif mode == "env":
        result = _measure_env(name, n)
    elif mode == "protocol":
        result = _measure_protocol(name, n)
    else:
        result = _measure_run(name, n)
    # the JSON contract (docs/ARCHITECTURE.md, "Command line") knows two modes: in process (sim) or as
    # processes over zenoh (run, floor)
    return {"name": name, "mode": "run" if mode in ("run", *FLOOR_MODES) else "sim", "grid": [side, side],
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


def _num(r: dict, key: str, fmt: str, scale: float = 1.0) -> str:
    value = r.get(key)
    return "-" if value is None else format(value * scale, fmt)


def _table(rows: list[dict]) -> str:
    head = ("row", "mode", "grid", "m", "steps", "ms/step", "x sim", "cpu ms/step", "decide ms/searcher", "msgs/step",
            "kB/step", "recv/searcher", "kB/searcher", "start s", "RSS MB")
    lines = []
    for r in rows:
        if r["name"].startswith("phase1"):
            decide = f"Phase 1 {r['phase1_s']:.2f} s"
        else:
            decide = _num(r, "decision_ms_per_searcher", ".3f")
        lines.append((
            r["name"], r["mode"], "x".join(map(str, r["grid"])), str(r["searchers"]), str(r["steps"]),
            f"{r['ms_per_step']:.2f}" + (f" ({r['ms_per_step_runs'][0]:.2f}-{r['ms_per_step_runs'][-1]:.2f})"
                                         if "ms_per_step_runs" in r else ""),
            _num(r, "overhead_vs_sim", ".2f"), f"{r['cpu_ms_per_step']:.2f}", decide,
            _num(r, "messages_per_step", ".1f"), _num(r, "bytes_per_step", ".2f", 1e-3),
            _num(r, "received_per_searcher_per_step", ".2f"), _num(r, "kb_received_per_searcher_per_step", ".2f"),
            _num(r, "startup_s", ".1f"), f"{r['peak_rss_mb']:.0f}",
        ))
    widths = [max(len(x) for x in col) for col in zip(head, *lines)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*x) for x in lines])


def _size(row: dict) -> str:
    return f"{row['grid'][0]}x{row['grid'][1]} m={row['searchers']}"


def _over(row: dict, by_name: dict[str, dict], mode: str, key: str) -> float | None:
    """Set ``row[key]`` to its ms per step over that of the row of ``mode`` of its grid and team; the ms per step
    it adds to that row (None, and no ratio, if that row was not measured)."""
    other = by_name.get(sim_row_of(row["name"], mode))
    if other is None:
        return None
    row[key] = row["ms_per_step"] / other["ms_per_step"]
    return row["ms_per_step"] - other["ms_per_step"]


def ratio_notes(by_name: dict[str, dict]) -> list[str]:
    """Set ``overhead_vs_sim`` on every run and floor row whose sim row (:func:`sim_row_of`) was measured,
    ``overhead_vs_floor`` on every run and checked row whose floor row was, and ``overhead_vs_checked`` on every
    run row whose checked row was; the notes that say so."""
    notes = []
    cpus = os.cpu_count() or 1
    for name, row in by_name.items():
        mode = ROWS[name][0]
        sim = by_name.get(sim_row_of(name)) if mode in ("run", "env", *FLOOR_MODES) else None
        if mode == "protocol":
            notes.append(f"policy protocol ({name}): {row['protocol_ms_per_decision']:.4f} ms per decision over the "
                         f"trivial plug-in's own decide ({row['decide_alone_ms']:.4f} ms)")
        if sim is None:
            continue
        row["overhead_vs_sim"] = ratio = row["ms_per_step"] / sim["ms_per_step"]
        extra = row["ms_per_step"] - sim["ms_per_step"]
        if mode == "run":
            text = (f"mts run / mts sim ({_size(row)}, ms per step): {ratio:.2f}; the run's extra {extra:.2f} ms per "
                    f"step goes to its {row['messages_per_step']:.1f} messages ("
                    f"{row.get('received_per_searcher_per_step', 0.0):.1f} taken in per searcher) and their hand-overs "
                    f"between processes (its decisions: {row['decision_ms_per_searcher']:.3f} ms per searcher, of which "
                    f"{row['decision_cpu_ms_per_searcher']:.3f} ms on a CPU); its processes kept "
                    f"{row['cpu_ms_per_step'] / (row['ms_per_step'] * cpus):.0%} of the {cpus} CPUs busy")
            added = _over(row, by_name, "floor", "overhead_vs_floor")
            if added is not None:
                text += (f"; mts run / protocol floor: {row['overhead_vs_floor']:.2f} (mts run adds {added:.2f} ms per "
                         f"step to the floor: validation, bookkeeping, the real model in processes)")
            added = _over(row, by_name, "checked", "overhead_vs_checked")
            if added is not None:
                text += (f"; mts run / checked floor: {row['overhead_vs_checked']:.2f} (the model in processes and "
                         f"the roles' bookkeeping: {added:.2f} ms per step)")
        elif mode == "env":
            bare = sim["ms_per_step"] - sim["decision_ms_per_step"]
            row["overhead_vs_sim_without_decisions"] = row["ms_per_step"] / bare
            text = (f"env.step / mts sim ({_size(row)}, ms per step): {ratio:.2f} (the sim's steps with the paper's "
                    f"decisions and its trace); over the sim's steps without the decisions ({bare:.2f} ms): "
                    f"{row['overhead_vs_sim_without_decisions']:.2f}")
        elif mode == "checked":
            text = (f"checked floor / mts sim ({_size(row)}): {ratio:.2f} (the floor with every message decoded and "
                    f"validated as the roles do)")
            added = _over(row, by_name, "floor", "overhead_vs_floor")
            if added is not None:
                text += (f"; checked floor / protocol floor: {row['overhead_vs_floor']:.2f} (the protocol's validation "
                         f"costs {added:.2f} ms per step here)")
        else:
            text = (f"protocol floor / mts sim ({_size(row)}): {ratio:.2f}, the lowest mts run's ratio can be on this "
                    f"machine ({row['ms_per_step']:.2f} ms per step for its {row['messages_per_step']:.1f} messages, "
                    f"the run's pattern with the searchers at their start, and the sim's work as busy loops)")
        notes.append(text)
    return notes


def select_rows(only: list[str], *, quick: bool) -> tuple[list[str], list[str]]:
    """The rows to measure, in table order, and the notes on those left out (``--quick`` leaves out
    :data:`FULL_ONLY`; a run row needs ``mts run``)."""
    names = list(only) or list(ROWS)
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        raise ConfigError(f"unknown bench row {unknown[0]!r}: expected one of {', '.join(ROWS)}")
    notes = []
    if quick and any(n in FULL_ONLY for n in names):
        skipped = [n for n in names if n in FULL_ONLY]
        names = [n for n in names if n not in FULL_ONLY]
        notes.append(f"{', '.join(skipped)} skipped with --quick (the full suite only: run without --quick)")
    if any(ROWS[n][0] == "run" for n in names):
        ok, why = run_available()
        if not ok:
            names = [n for n in names if ROWS[n][0] != "run"]
            notes.append(f"run row skipped: {why}")
    return names, notes


def main(args: argparse.Namespace) -> int:
    from common.contract.rundir import write_json

    if args.steps is not None and args.steps < 1:
        raise ConfigError(f"invalid --steps {args.steps}: must be an integer >= 1")
    repeat = args.repeat
    if repeat < 1:
        raise ConfigError(f"invalid --repeat {repeat}: must be an integer >= 1")
    names, notes = select_rows(args.only, quick=args.quick)
    # a floor row spends the times of its sim row of the same round: measure the floor rows last
    order = sorted(names, key=lambda n: ROWS[n][0] in FLOOR_MODES)
    runs: dict[str, list[dict]] = {name: [] for name in names}
    failed: dict[str, str] = {}  # row -> why its first failed measurement failed
    start = time.monotonic()
    total = len(order) * repeat
    for k in range(total):  # rounds over all rows: a drift of the machine's speed hits every row alike
        name = order[k % len(order)]
        sys.stderr.write(f"mts bench [{k + 1}/{total}] {name} ...")
        sys.stderr.flush()
        sim = runs.get(sim_row_of(name)) if ROWS[name][0] in FLOOR_MODES else None
        work = sim[-1] if sim else None
        try:
            runs[name].append(_child(name, quick=args.quick, steps=args.steps, work=work))
        except RunError as exc:  # the other rows go on (a big run may not start on a loaded machine)
            failed.setdefault(name, str(exc))
            sys.stderr.write(f" failed ({time.monotonic() - start:.0f} s so far)\n")
            continue
        sys.stderr.write(f" done ({time.monotonic() - start:.0f} s so far)\n")
    rows = [_median_run(runs[name]) for name in names if runs[name]]
    notes += ratio_notes({r["name"]: r for r in rows})
    notes += [why + ("" if runs[name] else " (no measurement of it)") for name, why in failed.items()]
    print(_table(rows))
    for note in notes:
        print(note)
    print(f"({os.cpu_count()} CPUs; ms/step is wall time, cpu ms/step the CPU time of the row's processes, for "
          f"mts run all of them together: in a sim row their gap is contention; recv/searcher and kB/searcher: "
          f"messages and payload kB each searcher process took in per step)")
    if args.json:
        write_json(Path(args.json), rows)
    png = args.png or (str(Path(args.json).with_suffix(".png")) if args.json else None)
    if png:
        from common.cli.bench_plot import plot

        print(f"figure: {plot(rows, Path(png))}")
    if failed:
        print(f"mts bench: {len(failed)} row(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1  # a run failure, as the roles' exit codes say (2 is bad input)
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

"""One bench row measured in this process: the child side of :mod:`common.bench.runner`
(``python -m common.bench.measure --row NAME`` prints the row as one JSON line), so that its peak RSS is its own.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common.bench import testbed
from common.bench.rows import FLOOR_MODES, FLOOR_WORK, RECORDED, ROWS, overrides, sim_row_of
from common.errors import ConfigError, MtsError, RunError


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

    config = configfile.load(None, overrides=overrides(name, steps))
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
    recorded = {}
    with tempfile.TemporaryDirectory(prefix="mts-bench-") as tmp, TraceWriter(Path(tmp) / "trace.jsonl") as trace:
        trace.write(header_record(config, mode="sim", target_table=value.config_hash))
        rec = None
        if name in RECORDED:  # as mts sim records: every step logged and flushed, merged at the end
            from common.recording.files import merge_recordings, part_path
            from common.recording.recorder import Recorder, recorded_steps

            rec = Recorder(part_path(tmp, "sim"), recording_id="bench", role="sim", config=config)
            rec.open()  # rerun imported and the static data sent before the steps, as mts sim does
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for record in recorded_steps(sim, rec) if rec is not None else sim.records():
            t0 = time.perf_counter()
            trace.write(record)
            trace_s += time.perf_counter() - t0
            done += record["type"] == "step"
        if rec is not None:
            rec.close()
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        if rec is not None:
            merge0 = time.perf_counter()
            merged = merge_recordings([rec.path], Path(tmp) / "recording.rrd")
            recorded = {"recorder_ms_per_step": rec.cost()["ms_per_step"],
                        "recorder_cpu_ms_per_step": rec.cost()["cpu_ms_per_step"],
                        # all roles' recording over the team: an upper bound on a searcher's share
                        "recorder_ms_per_searcher_step": rec.cost()["ms_per_step"] / len(sim.searchers),
                        "record_bytes_per_step": merged.stat().st_size / max(done, 1),
                        "merge_s": time.perf_counter() - merge0}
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
        **recorded,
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
    from common.bench.floor import Plan
    from common.contract import configfile

    assignments = overrides(name, steps)
    with tempfile.TemporaryDirectory(prefix="mts-bench-run-") as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "common.cli", "run", "--quiet", "--out", str(out), "--seed", "0"]
        if name not in RECORDED:
            command.insert(4, "--no-record")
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
            recorded = {}
            if name in RECORDED:  # the recorders' own cost (their step calls and flushes), and the file
                costs = [r["recording"] for r in roles if r.get("recording")]
                searcher_costs = [r["recording"] for r in searchers if r.get("recording")]
                recorded = {
                    "recorder_ms_per_step": sum(c["ms_per_step"] for c in costs),
                    "recorder_cpu_ms_per_step": sum(c["cpu_ms_per_step"] for c in costs),
                    "recorder_cpu_ms_per_searcher_step": sum(c["cpu_ms_per_step"] for c in searcher_costs)
                    / max(len(searcher_costs), 1),
                    "recorder_ms_per_searcher_step": sum(c["ms_per_step"] for c in searcher_costs)
                    / max(len(searcher_costs), 1),
                    "record_bytes_per_step": (out / "recording.rrd").stat().st_size / done,
                    # after the steps, not in cpu_ms_per_step: the server's last checkpoint and rerun writing it
                    "recorder_close_cpu_s": sum(float(c.get("close_cpu_s", 0.0)) for c in costs),
                }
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
        # the recovery's asks again and the late messages of all roles (a clean run's few: docs/recovery.md)
        "asked_per_step": messages.get("asked", 0) / done,
        "late_per_step": messages.get("late", 0) / done,
        "bytes_per_step": messages["bytes_sent"] / done,
        **received,
        # the mean send_to at the start positions (the goal of the messages a searcher takes: 3 + this)
        "neighbours_per_searcher": Plan(configfile.load(None, overrides=assignments)).mean_neighbours(),
        "startup_s": None if startup_s is None else float(startup_s),  # launch to the first step
        "steps": done,
        "processes": len(summary.get("processes", [])),
        "peak_rss_mb": usage.ru_maxrss / 1024.0,  # the largest process of the run
        **recorded,
    }


def _measure_hosts(name: str, steps: int) -> dict:
    """``mts run --hosts`` over three hosts of :mod:`common.bench.fabric`: the server and the target on ``a``, the
    team in three runs of ids (by start position) on ``a``, ``b`` and ``c``. Each host's link is read at the
    first and the last step: the bytes and packets crossing between hosts a step (zenoh's wheel keeps no
    per-router message counts, so the links' packets stand for them)."""
    from common.bench.fabric import Fabric, FabricUnavailable

    _, _, team, _, _, _ = ROWS[name]
    third = -(-team // 3)
    placement = {h: list(range(k * third, min(team, (k + 1) * third))) for k, h in enumerate("abc")}
    try:
        fabric = Fabric(list(placement))
        fabric.__enter__()
    except FabricUnavailable as exc:
        raise RunError(f"the hosts rows need network namespaces (root and iproute2): {exc}") from None
    try:
        with tempfile.TemporaryDirectory(prefix="mts-bench-hosts-") as tmp:
            out = Path(tmp) / "run"
            command = [sys.executable, "-m", "common.cli", "run", "--quiet", "--no-record", "--out", str(out),
                       "--seed", "0", "--hosts", fabric.hosts_file(Path(tmp) / "hosts.toml", placement)]
            for assignment in overrides(name, steps):
                command += ["--set", assignment]
            proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            marks: dict[int, dict] = {}
            while proc.poll() is None and len(marks) < 2:
                done = _steps_in(out / "trace.jsonl")
                for mark in (1, steps):
                    if done >= mark and mark not in marks:
                        marks[mark] = fabric.counters()
                time.sleep(0.02)
            _, stderr = proc.communicate()
            if proc.returncode != 0 or len(marks) < 2:
                last = (stderr.strip().splitlines() or ["(no output)"])[-1]
                raise RunError(f"mts run --hosts exited with {proc.returncode}: {last}")
            summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
            step_cpu_s = sum(float(json.loads(path.read_text(encoding="utf-8"))["step_cpu_s"] or 0.0)
                             for path in (out / "logs").glob("*.stats.json"))
    finally:
        fabric.__exit__()
    done = int(summary["steps"])
    per = {h: {k: (marks[steps][h][k] - marks[1][h][k]) / (steps - 1) for k in ("bytes", "packets")}
           for h in placement}
    return {
        "ms_per_step": 1e3 * float(summary["wall_s"]) / done,
        "cpu_ms_per_step": 1e3 * step_cpu_s / done,  # the roles' (not the routers')
        "messages_per_step": summary["messages"]["sent"] / done,
        "bytes_per_step": summary["messages"]["bytes_sent"] / done,
        # a byte from one host to another passes two ports of the switch: the sum over the hosts halved
        "cross_bytes_per_step": sum(v["bytes"] for v in per.values()) / 2,
        "cross_packets_per_step": sum(v["packets"] for v in per.values()) / 2,
        "host_bytes_per_step": {h: v["bytes"] for h, v in per.items()},
        # between two hosts, from the three ports (each host's port carries its traffic with both others)
        "between_bytes_per_step": {f"{x}-{y}": (per[x]["bytes"] + per[y]["bytes"] - per[z]["bytes"]) / 2
                                   for x, y, z in (("a", "b", "c"), ("a", "c", "b"), ("b", "c", "a"))},
        "host_packets_per_step": {h: v["packets"] for h, v in per.items()},
        "startup_s": summary.get("startup_s"),
        "steps": done,
        "processes": len(summary.get("processes", [])),
        "peak_rss_mb": _peak_rss_mb(resource.RUSAGE_CHILDREN),
    }


def _steps_in(trace: Path) -> int:
    try:
        with open(trace, encoding="utf-8") as handle:
            return sum(1 for line in handle if line.startswith('{"type":"step"'))
    except FileNotFoundError:
        return 0


def _measure_floor(name: str, steps: int, work: dict | None, *, checked: bool = False) -> dict:
    from common.bench import floor
    from common.contract import configfile

    if work is None:  # the sim row of the same grid and team, measured here
        work = _measure_sim(sim_row_of(name), steps)
    work = {key: float(work[key]) for key in FLOOR_WORK}
    config = configfile.load(None, overrides=overrides(name, steps))
    row = floor.measure(config=config, steps=steps, work=work, checked=checked)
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
        result = testbed.measure_env(name, n)
    elif mode == "protocol":
        result = testbed.measure_protocol(name, n)
    elif mode == "hosts":
        result = _measure_hosts(name, n)
    else:
        result = _measure_run(name, n)
    # the JSON contract (docs/contracts.md, "Command line") knows two modes: in process (sim) or as
    # processes over zenoh (run, floor)
    return {"name": name, "mode": "run" if mode in ("run", "hosts", *FLOOR_MODES) else "sim", "grid": [side, side],
            "searchers": searchers, **result}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m common.bench.measure", description="measure one bench row")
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
    sys.exit(main())

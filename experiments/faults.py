"""Beyond the paper: how does the networked swarm search under faults? E1 (the defaults) as real
``mts run`` processes, over many seeds, with seeded message faults and process crashes and restarts.

usage: python experiments/faults.py [--seeds 10] [--scenarios NAME ...] [--json FILE] [--png FILE]
                                    [--set k=v ...]

Every scenario runs the same seeds. Per scenario it prints: runs that finished, runs that failed
(a fault they did not survive, with its one-line reason as it happens), detection rate,
median and quartiles of the detection step among detected runs (a run that never
detects is censored at max_steps), false detections, the reports missing per run
(lost, or from a dead searcher) and the wall time per step. ``--png`` draws the
detection steps as box plots (matplotlib: the ``campaign`` extra).

Recovery (``network.recover``, on by default) asks again for every lost message.
The scenarios marked ``no-recovery`` turn it off and run with ``network.deadline_ms
= 50``: the server waits that long for a report that will never come (the default
5 s would make them slow, not different), and a lost message is missing evidence.
The column ``= clean`` counts the runs whose step lines are byte-identical to the
``none`` run of the same seed (run first whenever any scenario is asked for).

The ``host-`` scenarios run on three hosts made of network namespaces
(``common/bench/fabric.py``, ``mts run --hosts``: the server, the target and searcher 0
on ``a``, searcher 1 on ``b``, the others on ``c``): ``b``'s router killed and restarted,
``b`` cut off for 2 s (its link down), and every message late. They need root and
iproute2; elsewhere each of their runs fails with a note saying so.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from tqdm import tqdm

from common.campaign.statistics import group_stats
from common.contract import configfile
from common.contract.trace import read_trace, step_lines
from common.errors import MtsError
from common.runtime.tables import target_value

NO_RECOVERY = ("network.recover=false", "network.deadline_ms=50")
CHANNELS = ("belief", "coverage", "report", "sense")


def _every_channel(**spec) -> str:
    return "".join(f"[messages.{c}]\n" + "".join(f"{k} = {v}\n" for k, v in spec.items()) for c in CHANNELS)


# name -> (faults file text, extra config overrides)
SCENARIOS: dict[str, tuple[str, tuple[str, ...]]] = {
    "none": ("", ()),
    "latency-10ms": (_every_channel(delay_ms=10, jitter_ms=5), ()),
    "report-drop-30%-no-recovery": ("[messages.report]\ndrop = 0.3\n", NO_RECOVERY),
    "report-drop-30%": ("[messages.report]\ndrop = 0.3\n", ()),
    "all-drop-30%-no-recovery": (_every_channel(drop=0.3), NO_RECOVERY),
    "all-drop-30%": (_every_channel(drop=0.3), ()),
    "all-drop-50%": (_every_channel(drop=0.5), ()),
    "all-drop-30%+dup+reorder": (_every_channel(drop=0.3, duplicate=0.2, reorder=0.2, delay_ms=1, jitter_ms=2), ()),
    "slow-target-50ms": ('[[process]]\nrole = "target"\nstall_ms = 50\n', ()),
    "searcher-crash": ('[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 10\n', ()),
    "searcher-restart": ('[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 10\nrestart_after_s = 0.5\n', ()),
    "server-restart": ('[[process]]\nrole = "server"\nkill_at_step = 10\nrestart_after_s = 0.5\n', ()),
    "target-restart": ('[[process]]\nrole = "target"\nkill_at_step = 10\nrestart_after_s = 0.5\n', ()),
    "searcher-partition-300ms": ('[[process]]\nrole = "searcher"\nid = 1\npartition_at_step = 10\npartition_ms = 300\n', ()),
    "server-partition-300ms": ('[[process]]\nrole = "server"\npartition_at_step = 10\npartition_ms = 300\n', ()),
    # on three hosts (HOST_SCENARIOS): a router per host, host b holding searcher 1
    "host-router-restart": ('[[process]]\nrole = "router"\nhost = "b"\nkill_at_step = 10\nrestart_after_s = 0.5\n', ()),
    "host-cut-2s": ("", ()),  # host b's link down for HOST_CUT_S at step 10
    "host-latency-5ms": (_every_channel(delay_ms=5, jitter_ms=5), ()),
}


HOST_SCENARIOS = ("host-router-restart", "host-cut-2s", "host-latency-5ms")
HOST_CUT_S, HOST_CUT_AT = 2.0, 10


def _on_hosts(fabric, argv: list[str], workdir: Path, config: dict, scenario: str, out: Path):
    """``argv`` with ``--hosts`` on ``fabric``, and for ``host-cut-2s`` the end of its cut (a thread that waits for
    its step, cuts host b off for ``HOST_CUT_S`` and lets it back): a function that stops the thread, the link up
    again, before the next run (None for the other scenarios)."""
    ids = [s["id"] for s in config["searchers"]]
    placement = {"a": ids[:1], "b": ids[1:2], "c": ids[2:]}
    argv = [*argv, "--hosts", fabric.hosts_file(workdir / "hosts.toml", placement)]
    if scenario != "host-cut-2s":
        return argv, None

    def cut() -> None:
        trace = out / "trace.jsonl"
        while not stop.is_set():
            if trace.exists() and trace.read_text(encoding="utf-8").count('{"type":"step"') >= HOST_CUT_AT:
                fabric.cut(fabric.hosts[1], off=True)
                try:
                    stop.wait(HOST_CUT_S)  # a run over sooner ends the cut with it
                finally:
                    fabric.cut(fabric.hosts[1], off=False)
                return
            stop.wait(0.01)

    stop = threading.Event()
    thread = threading.Thread(target=cut, daemon=True)
    thread.start()

    def end() -> None:
        stop.set()
        thread.join()

    return argv, end


def one_run(scenario: str, seed: int, overrides: list[str], workdir: Path, fabric=None, config=None) -> dict:
    """``mts run`` of one scenario and seed; its row (the run's end, missing reports, counters)."""
    faults_text, extra = SCENARIOS[scenario]
    out = workdir / f"{scenario}-{seed}"
    if scenario in HOST_SCENARIOS and not hasattr(fabric, "hosts"):
        tqdm.write(f"faults.py: {scenario} seed {seed}: the run failed: {fabric}")
        return {"scenario": scenario, "seed": seed, "exit_code": None, "failed": str(fabric)}
    argv = [sys.executable, "-m", "common.cli", "run", "--quiet", "--no-record", "--out", str(out),
            "--seed", str(seed)]
    for item in [*overrides, *extra]:
        argv += ["--set", item]
    if faults_text:
        faults = workdir / f"{scenario}.toml"
        faults.write_text(faults_text, encoding="utf-8")
        argv += ["--faults", str(faults)]
    end = None
    if scenario in HOST_SCENARIOS:
        argv, end = _on_hosts(fabric, argv, workdir, config, scenario, out)
    try:
        proc = subprocess.run(argv, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    finally:
        if end is not None:
            end()  # host b's link is up again before the next run
    try:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        header, steps, end = read_trace(out / "trace.jsonl")
    except (OSError, ValueError) as exc:
        raise SystemExit(f"faults.py: {scenario} seed {seed}: no result ({exc}); mts run said: "
                         f"{proc.stderr.strip()[-300:]}") from None
    if end is None:  # the run failed (a fault it did not survive): a row of its own, counted apart
        reason = proc.stderr.strip().splitlines()[-1][:300] if proc.stderr.strip() else f"exit code {proc.returncode}"
        tqdm.write(f"faults.py: {scenario} seed {seed}: the run failed: {reason}")
        return {"scenario": scenario, "seed": seed, "exit_code": proc.returncode, "failed": reason}
    missing = sum(1 for step in steps for s in step["searchers"] if s["obs"] is None)
    cpu_s = 0.0
    for stats in (out / "logs").glob("*.stats.json"):
        cpu_s += json.loads(stats.read_text(encoding="utf-8")).get("step_cpu_s") or 0.0
    return {
        "scenario": scenario, "seed": seed, "exit_code": proc.returncode, "steps": end["steps"],
        "detected_at": end["detected_at"], "correct": end["correct"], "max_steps": header["config"]["max_steps"],
        "wall_s": summary["wall_s"], "cpu_s": cpu_s, "ms_per_step": 1000 * summary["wall_s"] / end["steps"],
        "missing_reports": missing, "dropped": summary["messages"]["dropped"], "late": summary["messages"]["late"],
        "recovered": summary["messages"].get("recovered", 0),
        "steps_sha256": hashlib.sha256("".join(step_lines(out / "trace.jsonl")).encode()).hexdigest(),
    }


def _fmt(x) -> str:
    return "-" if x is None else f"{x:g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), metavar="NAME",
                        help=f"default: all of {', '.join(SCENARIOS)}")
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--png", metavar="FILE", help="box plots of the detection steps per scenario")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    unknown = [s for s in args.scenarios if s not in SCENARIOS]
    if unknown or args.seeds < 1:
        print(f"faults.py: unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}" if unknown
              else f"faults.py: --seeds {args.seeds}: must be at least 1", file=sys.stderr)
        return 2
    try:
        config = configfile.load(None, overrides=args.overrides)
    except MtsError as exc:
        print(f"faults.py: {exc}", file=sys.stderr)
        return 2
    target_value(config)  # Phase 1 once, before the runs (mts run would train it in the first run)
    rows = []
    with tempfile.TemporaryDirectory(prefix="mts-faults-") as tmp:
        scenarios = ["none", *[s for s in args.scenarios if s != "none"]]  # the clean runs to compare with
        jobs = [(s, seed) for s in scenarios for seed in range(args.seeds)]
        with contextlib.ExitStack() as stack:
            fabric = None
            if any(s in HOST_SCENARIOS for s in scenarios):
                from common.bench.fabric import Fabric, FabricUnavailable

                try:
                    fabric = stack.enter_context(Fabric(["a", "b", "c"]))
                except FabricUnavailable as exc:
                    fabric = f"the host- scenarios need network namespaces (root and iproute2): {exc}"
            for scenario, seed in tqdm(jobs, desc="mts run", unit="run"):
                rows.append(one_run(scenario, seed, args.overrides, Path(tmp), fabric, config))
    table = {}
    clean = {r["seed"]: r["steps_sha256"] for r in rows if r["scenario"] == "none" and "failed" not in r}
    for scenario in scenarios:
        runs = [r for r in rows if r["scenario"] == scenario and "failed" not in r]
        failed = [r for r in rows if r["scenario"] == scenario and "failed" in r]
        if not runs:
            table[scenario] = {"runs": 0, "failed": len(failed), "per_run": [], "failures": failed}
            continue
        stats = group_stats(runs)
        table[scenario] = {**stats, "mean_missing_reports": sum(r["missing_reports"] for r in runs) / len(runs),
                           "median_ms_per_step": sorted(r["ms_per_step"] for r in runs)[len(runs) // 2],
                           "mean_recovered": sum(r["recovered"] for r in runs) / len(runs),
                           "same_as_clean": sum(r["steps_sha256"] == clean.get(r["seed"]) for r in runs),
                           "nonzero_exits": sum(r["exit_code"] != 0 for r in runs),
                           "failed": len(failed), "per_run": runs, "failures": failed}
    print("| scenario | runs | failed | = clean | detected | median step | quartiles | missing reports / run "
          "| recovered / run | ms / step | exit != 0 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for scenario, row in table.items():
        if not row["runs"]:
            print(f"| {scenario} | 0 | {row['failed']} | | | | | | | | |")
            continue
        print(f"| {scenario} | {row['runs']} | {row['failed']} | {row['same_as_clean']} | "
              f"{100 * row['detection_rate']:.0f} % | {_fmt(row['median'])} | {_fmt(row['q1'])} - {_fmt(row['q3'])} | "
              f"{row['mean_missing_reports']:.1f} | {row['mean_recovered']:.1f} | {row['median_ms_per_step']:.1f} | "
              f"{row['nonzero_exits']} |")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump({"overrides": args.overrides, "seeds": args.seeds, "table": table}, handle, indent=1)
    if args.png:
        from common.campaign.figures import boxplot  # lazy: matplotlib: the campaign extra

        groups = [{"label": s, "runs": row["runs"], "steps": [r["detected_at"] for r in row["per_run"]
                                                             if r["detected_at"] is not None]}
                  for s, row in table.items()]
        boxplot(Path(args.png), groups=groups, title=f"E1 under faults, mts run, {args.seeds} seeds per scenario",
                xlabel="scenario", limit=config["max_steps"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

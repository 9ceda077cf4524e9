"""Beyond the paper: how does the networked swarm search under faults? E1 (the defaults) as real
``mts run`` processes, over many seeds, with seeded message faults and process crashes and restarts.

usage: python experiments/faults.py [--seeds 10] [--scenarios NAME ...] [--json FILE] [--png FILE]
                                    [--set k=v ...]

Every scenario runs the same seeds. Per scenario it prints: runs, detection rate,
median and quartiles of the detection step among detected runs (a run that never
detects is censored at max_steps), false detections, the reports missing per run
(lost, or from a dead searcher) and the wall time per step. ``--png`` draws the
detection steps as box plots (matplotlib: the ``campaign`` extra).

The drop scenarios run with ``network.deadline_ms = 50``: the server waits that
long for a report that will never come (the default 5 s would make them slow,
not different); every other scenario keeps the defaults.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from tqdm import tqdm

from common.campaign.analysis import group_stats
from common.contract import configfile
from common.contract.trace import read_trace
from common.errors import MtsError
from common.runtime.tables import target_value

DROP_DEADLINE = ("network.deadline_ms=50",)
# name -> (faults file text, extra config overrides)
SCENARIOS: dict[str, tuple[str, tuple[str, ...]]] = {
    "none": ("", ()),
    "latency-10ms": ("".join(f"[messages.{c}]\ndelay_ms = 10\njitter_ms = 5\n"
                             for c in ("belief", "coverage", "report", "sense")), ()),
    "report-drop-10%": ("[messages.report]\ndrop = 0.1\n", DROP_DEADLINE),
    "report-drop-30%": ("[messages.report]\ndrop = 0.3\n", DROP_DEADLINE),
    "report-drop-60%": ("[messages.report]\ndrop = 0.6\n", DROP_DEADLINE),
    "searcher-crash": ('[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 10\n', ()),
    "searcher-restart": ('[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 10\nrestart_after_s = 0.5\n', ()),
    "server-restart": ('[[process]]\nrole = "server"\nkill_at_step = 10\nrestart_after_s = 0.5\n', ()),
}


def one_run(scenario: str, seed: int, overrides: list[str], workdir: Path) -> dict:
    """``mts run`` of one scenario and seed; its row (the run's end, missing reports, counters)."""
    faults_text, extra = SCENARIOS[scenario]
    out = workdir / f"{scenario}-{seed}"
    argv = [sys.executable, "-m", "common.cli", "run", "--quiet", "--no-record", "--out", str(out),
            "--seed", str(seed)]
    for item in [*overrides, *extra]:
        argv += ["--set", item]
    if faults_text:
        faults = workdir / f"{scenario}.toml"
        faults.write_text(faults_text, encoding="utf-8")
        argv += ["--faults", str(faults)]
    proc = subprocess.run(argv, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    try:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        header, steps, end = read_trace(out / "trace.jsonl")
    except (OSError, ValueError) as exc:
        raise SystemExit(f"faults.py: {scenario} seed {seed}: no result ({exc}); mts run said: "
                         f"{proc.stderr.strip()[-300:]}") from None
    if end is None:
        raise SystemExit(f"faults.py: {scenario} seed {seed}: the run did not finish; mts run said: "
                         f"{proc.stderr.strip()[-300:]}")
    missing = sum(1 for step in steps for s in step["searchers"] if s["obs"] is None)
    cpu_s = 0.0
    for stats in (out / "logs").glob("*.stats.json"):
        cpu_s += json.loads(stats.read_text(encoding="utf-8")).get("step_cpu_s") or 0.0
    return {
        "scenario": scenario, "seed": seed, "exit_code": proc.returncode, "steps": end["steps"],
        "detected_at": end["detected_at"], "correct": end["correct"], "max_steps": header["config"]["max_steps"],
        "wall_s": summary["wall_s"], "cpu_s": cpu_s, "ms_per_step": 1000 * summary["wall_s"] / end["steps"],
        "missing_reports": missing, "dropped": summary["messages"]["dropped"], "late": summary["messages"]["late"],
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
        jobs = [(s, seed) for s in args.scenarios for seed in range(args.seeds)]
        for scenario, seed in tqdm(jobs, desc="mts run", unit="run"):
            rows.append(one_run(scenario, seed, args.overrides, Path(tmp)))
    table = {}
    for scenario in args.scenarios:
        runs = [r for r in rows if r["scenario"] == scenario]
        stats = group_stats(runs)
        table[scenario] = {**stats, "mean_missing_reports": sum(r["missing_reports"] for r in runs) / len(runs),
                           "median_ms_per_step": sorted(r["ms_per_step"] for r in runs)[len(runs) // 2],
                           "per_run": runs}
    print("| scenario | runs | detected | median step | quartiles | false detections | missing reports / run "
          "| ms / step |")
    print("|---|---|---|---|---|---|---|---|")
    for scenario, row in table.items():
        fdr = "-" if row["false_detection_rate"] is None else f"{100 * row['false_detection_rate']:.0f} %"
        print(f"| {scenario} | {row['runs']} | {100 * row['detection_rate']:.0f} % | {_fmt(row['median'])} | "
              f"{_fmt(row['q1'])} - {_fmt(row['q3'])} | {fdr} | {row['mean_missing_reports']:.1f} | "
              f"{row['median_ms_per_step']:.1f} |")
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

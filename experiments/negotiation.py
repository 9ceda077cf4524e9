"""Beyond the paper: does exchanging intended positions within a step (``negotiation_rounds = K``)
detect the target sooner?  E1 (the defaults) for K = 0 (the paper), 1, 2 over many seeds, in process.

usage: python experiments/negotiation.py [--seeds 30] [--rounds 0 1 2] [--jobs 2] [--json FILE] [--set k=v ...]

Prints, per K: runs, detection rate, median and quartiles of the detection step
among detected runs (a run that never detects is censored at max_steps), and the
false-detection rate among detected runs.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from common.contract import configfile
from common.model.sim import Simulation
from common.runtime.tables import target_value


def one_run(overrides: tuple[str, ...], seed: int) -> dict:
    config = configfile.load(None, overrides=overrides, seed=seed)
    sim = Simulation(config, target_value(config, quiet=True))
    end = None
    for record in sim.records():
        end = record
    return {"seed": seed, "steps": end["steps"], "detected_at": end["detected_at"], "correct": end["correct"]}


def summarise(runs: list[dict]) -> dict:
    detected = [r for r in runs if r["detected_at"] is not None]
    steps = np.array([r["detected_at"] for r in detected], dtype=float)
    q1, med, q3 = (np.percentile(steps, [25, 50, 75]).tolist() if len(steps) else [None] * 3)
    return {
        "runs": len(runs), "detected": len(detected), "detection_rate": len(detected) / len(runs),
        "median": med, "q1": q1, "q3": q3,
        "false_detection_rate": (sum(not r["correct"] for r in detected) / len(detected)) if detected else None,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--rounds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args(argv)
    target_value(configfile.load(None, overrides=args.overrides))  # train once, before the workers
    jobs = [(tuple([*args.overrides, f"negotiation_rounds={k}"]), seed) for k in args.rounds for seed in range(args.seeds)]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(one_run, *zip(*jobs)))
    else:
        results = [one_run(*job) for job in jobs]
    table = {}
    for k in args.rounds:
        runs = [r for (ov, _), r in zip(jobs, results) if ov[-1] == f"negotiation_rounds={k}"]
        table[k] = {**summarise(runs), "per_run": runs}
    print("| K | runs | detected | median step | quartiles | false detections |")
    print("|---|---|---|---|---|---|")
    def fmt(x) -> str:
        return "-" if x is None else f"{x:g}"

    for k, row in table.items():
        fdr = "-" if row["false_detection_rate"] is None else f"{100 * row['false_detection_rate']:.0f} %"
        print(f"| {k} | {row['runs']} | {100 * row['detection_rate']:.0f} % | {fmt(row['median'])} | "
              f"{fmt(row['q1'])} - {fmt(row['q3'])} | {fdr} |")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump({"overrides": args.overrides, "seeds": args.seeds, "table": table}, handle, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

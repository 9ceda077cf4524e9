"""Two bench rows run in pairs, alternately, and their difference with its interval: is B slower than A?

``python scripts/paired_rows.py run-10x10-m3 run-10x10-m3-rec --pairs 8`` runs each pair's two rows one
after the other (``python -m common.bench.measure --row NAME``, a fresh process each), A first in even
pairs and B first in odd ones, so a drift of the machine's load falls on both. It prints one JSON line
a run, then per field (wall ms a step, the processes' CPU ms a step, asks again and late messages a
step): the medians of A and B, the mean of B - A over the pairs with its 95 % t interval, and the
geometric mean of B / A with its interval (a row that counts 0 on either side is left out of the ratio), and
in how many untied pairs B was above A with the exact sign test's p. An interval that holds 0 (or 1 for the
ratio) means the pairs cannot tell the rows apart.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.campaign.statistics import sign_test_p  # noqa: E402

FIELDS = ("ms_per_step", "cpu_ms_per_step", "asked_per_step", "late_per_step", "recorder_cpu_ms_per_step")
# Student's t, two-sided 95 %, by degrees of freedom (1 to 30); beyond, the normal's 1.96
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t_interval(values: list[float]) -> tuple[float, float, float] | None:
    """The mean of ``values`` and its 95 % t interval; None for fewer than 2 values."""
    n = len(values)
    if n < 2:
        return None
    mean = statistics.fmean(values)
    half = (T975[n - 2] if n - 1 <= len(T975) else 1.96) * statistics.stdev(values) / math.sqrt(n)
    return mean, mean - half, mean + half


def run_row(name: str, steps: int | None) -> dict:
    command = [sys.executable, "-m", "common.bench.measure", "--row", name, *(["--steps", str(steps)] if steps else [])]
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"paired_rows: row {name} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def summary(pairs: list[tuple[dict, dict]]) -> dict:
    out = {}
    for field in FIELDS:
        both = [(a[field], b[field]) for a, b in pairs if a.get(field) is not None and b.get(field) is not None]
        if not both:
            continue
        diff = t_interval([b - a for a, b in both])
        logs = [math.log(b / a) for a, b in both if a > 0 and b > 0]
        ratio = t_interval(logs)
        more = sum(b > a for a, b in both)
        untied = more + sum(b < a for a, b in both)
        out[field] = {"pairs": len(both), "median_a": statistics.median(a for a, _ in both),
                      "median_b": statistics.median(b for _, b in both),
                      # is B above A? the exact sign test over the untied pairs
                      "b_above_in": [more, untied], "sign_test_p": round(sign_test_p(more, untied), 4),
                      "difference": None if diff is None else [round(x, 4) for x in diff],
                      "ratio": None if ratio is None else [round(math.exp(x), 4) for x in ratio]}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a")
    parser.add_argument("b")
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=None, help="steps per run (default: the row's)")
    args = parser.parse_args()
    pairs = []
    for i in range(args.pairs):
        order = (args.a, args.b) if i % 2 == 0 else (args.b, args.a)
        got = {name: run_row(name, args.steps) for name in order}
        for name in order:
            print(json.dumps({"pair": i, **{k: got[name].get(k) for k in ("name", *FIELDS, "recorder_close_cpu_s")}}),
                  flush=True)
        pairs.append((got[args.a], got[args.b]))
    print(json.dumps({"a": args.a, "b": args.b, **summary(pairs)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

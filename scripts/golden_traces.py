"""Golden traces: the step lines of a fixed set of runs, to show a refactor changes no behaviour.

    python scripts/golden_traces.py write DIR      # sim and run traces of every case into DIR
    python scripts/golden_traces.py check DIR      # the same runs again, compared with DIR byte for byte

The cases: E1 seeds 1-3, a greedy searcher against the max_distance target, a heterogeneous team
with a negotiation round, and 64x64 with m = 16. Each runs as ``mts sim`` and as ``mts run``; the
step lines (``common.contract.trace.step_lines``) are what must not change. Exit 1 names every case
whose lines differ.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from common.contract.trace import step_lines

FAST_TRAINING = ("training.episodes=4", "training.steps=10", "training.belief_points=21")
HETERO_6 = ("searchers=[{id=0,pd=0.9,pf=0.1},{id=1,pd=0.8,pf=0.1},{id=2,pd=0.9,pf=0.1},{id=3,pd=0.8,pf=0.1},"
            "{id=4,pd=0.7,pf=0.2},{id=7,pd=0.8,pf=0.2}]")
CASES: dict[str, tuple[int, tuple[str, ...]]] = {
    "e1-seed1": (1, ("max_steps=120",)),
    "e1-seed2": (2, ("max_steps=120",)),
    "e1-seed3": (3, ("max_steps=120",)),
    "greedy-maxdist": (4, ("grid=[8,8]", "searchers.count=4", 'searcher_policy="greedy"',
                           'target_policy="max_distance"', "max_steps=60")),
    "hetero-K1": (5, ("grid=[24,24]", HETERO_6, "negotiation_rounds=1", 'target_policy="max_distance"',
                      "max_steps=30", "alpha=1e-6")),
    "64x64-m16": (6, ("grid=[64,64]", "searchers.count=16", "max_steps=15", "alpha=1e-6")),
}


def _run(mode: str, seed: int, assignments: tuple[str, ...], out: Path) -> list[str]:
    sets = [item for a in (*FAST_TRAINING, *assignments) for item in ("--set", a)]
    cmd = [sys.executable, "-m", "common.cli", mode, "--quiet", "--no-record", "--out", str(out), "--seed", str(seed),
           *sets]
    subprocess.run(cmd, check=True, timeout=900)
    return step_lines(out / "trace.jsonl")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("write", "check"))
    parser.add_argument("dir", type=Path)
    parser.add_argument("--only", action="append", default=None, help="one case (repeatable)")
    args = parser.parse_args()
    names = args.only or sorted(CASES)
    differ = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            seed, assignments = CASES[name]
            for mode in ("sim", "run"):
                lines = _run(mode, seed, assignments, Path(tmp) / f"{name}-{mode}")
                golden = args.dir / f"{name}-{mode}.jsonl"
                if args.action == "write":
                    args.dir.mkdir(parents=True, exist_ok=True)
                    golden.write_text("".join(lines))
                    print(f"{name} {mode}: {len(lines)} step lines written")
                    continue
                same = golden.read_text() == "".join(lines)
                print(f"{name} {mode}: {len(lines)} step lines, {'identical' if same else 'DIFFERENT'}")
                if not same:
                    differ.append(f"{name}-{mode}")
    if differ:
        print("different: " + ", ".join(differ))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

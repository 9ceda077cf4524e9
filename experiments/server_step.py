"""The server's step alone under each belief model: ``ServerModel.step`` (fusion, detection, prediction) on the
same reports, so the two models do the same work (docs/performance.md, "The categorical belief").

usage: python experiments/server_step.py [--steps 300] [--repeat 5]

Prints, per grid and team, the best CPU ms a step over ``--repeat`` rounds of ``--steps`` steps, with the
``uniform`` prediction (the Phase 1 choice is the same code under both models).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from common.model.agents import ServerModel
from common.model.config import resolve
from common.model.geometry import coverage_cells


def best_ms(side: int, m: int, model: str, *, steps: int, repeat: int) -> float:
    cfg = resolve(overrides=[f"grid=[{side},{side}]", f"searchers.count={m}", f"belief_model={model}",
                             'prediction="uniform"', "alpha=1e-6"])
    rng = np.random.default_rng(0)
    pos = {i: (int(rng.integers(side)), int(rng.integers(side))) for i in range(m)}
    bits = {i: rng.integers(0, 2, len(coverage_cells(pos[i], 1, (side, side)))).tolist() for i in range(m)}
    best = []
    for _ in range(repeat):
        server = ServerModel(config=cfg, value=None)
        start = time.process_time()
        for t in range(steps):
            server.step(t=t, reports={i: (pos[i], bits[i]) for i in range(m)}, target=(0, 0))
        best.append((time.process_time() - start) / steps * 1e3)
    return min(best)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    for side, m in ((10, 3), (64, 16), (128, 32)):
        ms = {model: best_ms(side, m, model, steps=args.steps, repeat=args.repeat)
              for model in ("bernoulli", "categorical")}
        print(f"{side}x{side} m={m}: server step, CPU ms: bernoulli {ms['bernoulli']:.3f}, "
              f"categorical {ms['categorical']:.3f}", flush=True)


if __name__ == "__main__":
    main()

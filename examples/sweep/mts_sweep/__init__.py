"""An example searcher policy for mts: sweep toward the most belief that no neighbour covers.

It follows the policy protocol of mts (docs/policies.md): a class built with the run's ``config`` and
its ``searcher_id``, whose ``decide(view, rng)`` returns one of ``view.moves``. It reads only what the
protocol gives it: the window of the belief around it and its neighbours' coverage, so it runs the same
in ``mts sim``, as a process of ``mts run`` and in the PettingZoo env.
"""

from __future__ import annotations

import numpy as np


class Sweep:
    """Go where the coverage square holds the most belief ``b`` outside the neighbours' coverage squares.

    Ties (equal sums) are broken uniformly at random from the searcher's own seeded stream ``rng``.
    """

    def __init__(self, *, config: dict, searcher_id: int):
        self.rs = config["sensing_radius"]
        self.rows, self.cols = config["grid"]

    @classmethod
    def radii(cls, config: dict) -> tuple[int, int]:
        """(decision radius, belief radius): it reads ``b`` within ``r_s + r_ms`` of its cell, and a
        neighbour's coverage square (radius ``r_s``) touches that region only within ``2 r_s + r_ms``."""
        rs, rm = config["sensing_radius"], config["searcher_mobility"]
        return 2 * rs + rm, rs + rm

    def decide(self, view, rng: np.random.Generator) -> tuple[int, int]:
        r0, c0 = view.origin
        free = np.array(view.prior, dtype=np.float64)  # the window of b(t); cells a neighbour covers count 0
        for qr, qc in view.neighbours.values():
            free[max(qr - self.rs - r0, 0): max(qr + self.rs + 1 - r0, 0),
                 max(qc - self.rs - c0, 0): max(qc + self.rs + 1 - c0, 0)] = 0.0
        rs = self.rs
        gains = [free[max(r - rs - r0, 0): r + rs + 1 - r0, max(c - rs - c0, 0): c + rs + 1 - c0].sum()
                 for r, c in view.moves]
        best = np.flatnonzero(np.isclose(gains, max(gains), rtol=0.0, atol=1e-12))
        return view.moves[int(best[rng.integers(len(best))]) if len(best) > 1 else int(best[0])]

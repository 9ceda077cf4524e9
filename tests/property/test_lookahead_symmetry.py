"""Behaviour of the lookahead through its public function: the value of a move does not depend on
which way the scene is drawn. Mirroring or transposing the grid, the belief, the positions and the
target's strategy together maps every move's value onto the value of the mirrored move."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from common.model.geometry import feasible_moves
from common.model.policies import SearchGeometry, Team, lookahead_values
from common.model.strategies import strategy_family

MAPS = {
    "mirror columns": (lambda b: b[:, ::-1], lambda p, s: (p[0], s[1] - 1 - p[1]), lambda pi: pi[:, ::-1]),
    "mirror rows": (lambda b: b[::-1, :], lambda p, s: (s[0] - 1 - p[0], p[1]), lambda pi: pi[::-1, :]),
    "transpose": (lambda b: b.T, lambda p, s: (p[1], p[0]), lambda pi: pi.T),
}


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(sorted(MAPS)), xi=st.sampled_from([0.0, 0.5]))
def test_lookahead_values_are_equivariant(seed, kind, xi):
    rng = np.random.default_rng(seed)
    rows, cols = (int(x) for x in rng.integers(2, 8, 2))
    shape = (rows, cols)
    radius = int(rng.integers(0, 2))
    position = (int(rng.integers(rows)), int(rng.integers(cols)))
    others = [((int(rng.integers(rows)), int(rng.integers(cols))), 0) for _ in range(int(rng.integers(0, 2)))]
    prior = rng.random(shape)
    names, pis = strategy_family(1)
    pi = pis[int(rng.integers(len(names)))]
    team = Team.from_sensors({0: (0.8, 0.1), 1: (0.8, 0.1)})
    belief_map, cell_map, pi_map = MAPS[kind]
    new_shape = belief_map(prior).shape

    def values(prior, pi, position, others, shape):
        return lookahead_values(
            prior=np.ascontiguousarray(prior), pi=np.ascontiguousarray(pi), position=position, own_type=0,
            others=others, team=team, geo=SearchGeometry(shape, radius, 1, 1), xi=xi, max_outcomes=4096,
            mc_samples=8, rng=np.random.default_rng(0),
        )

    v, mc = values(prior, pi, position, others, shape)
    w, mc2 = values(belief_map(prior), pi_map(pi), cell_map(position, shape),
                    [(cell_map(p, shape), k) for p, k in others], new_shape)
    assume(not mc and not mc2)  # Monte Carlo samples are drawn per cell, so they do not mirror
    moved = {m: x for m, x in zip(feasible_moves(cell_map(position, shape), 1, new_shape), w)}
    for m, x in zip(feasible_moves(position, 1, shape), v):
        assert abs(x - moved[cell_map(m, shape)]) <= 1e-9 * max(1.0, abs(x))

"""Properties of the baseline policies on random positions and beliefs."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from common.model.geometry import chebyshev, feasible_moves, window
from common.model.policies import SearchGeometry, greedy_choice, max_distance_target_move, random_target_move


@st.composite
def scene(draw):
    rows, cols = draw(st.integers(1, 8)), draw(st.integers(1, 8))
    cell = st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1))
    mobility = draw(st.integers(0, 2))
    return (rows, cols), draw(cell), draw(st.lists(cell, min_size=0, max_size=4)), mobility


@given(scene=scene(), seed=st.integers(0, 2**32 - 1))
def test_max_distance_target_maximises_min_chebyshev_distance(scene, seed):
    shape, position, searchers, mobility = scene
    rng = np.random.default_rng(seed)
    move = max_distance_target_move(position, mobility, shape, searchers, rng)
    moves = feasible_moves(position, mobility, shape)
    assert move in moves
    if searchers:
        best = max(min(chebyshev(m, s) for s in searchers) for m in moves)
        assert min(chebyshev(move, s) for s in searchers) == best


@given(scene=scene(), seed=st.integers(0, 2**32 - 1))
def test_random_target_move_is_feasible(scene, seed):
    shape, position, _, mobility = scene
    move = random_target_move(position, mobility, shape, np.random.default_rng(seed))
    assert move in feasible_moves(position, mobility, shape)
    assert chebyshev(move, position) <= mobility


@given(scene=scene(), radius=st.integers(0, 2), seed=st.integers(0, 2**32 - 1))
def test_greedy_picks_a_move_seeing_the_highest_belief(scene, radius, seed):
    shape, position, _, mobility = scene
    prior = np.random.default_rng(seed).random(shape)
    geo = SearchGeometry(shape, radius, mobility, 1)
    moves = feasible_moves(position, mobility, shape)
    k = greedy_choice(prior=prior, position=position, geo=geo)
    assert 0 <= k < len(moves)
    best = max(float(prior[window(m, radius, shape)].max()) for m in moves)
    assert float(prior[window(moves[k], radius, shape)].max()) == best

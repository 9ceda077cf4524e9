"""Protocol v2's two cuts change no decision: a searcher beyond the decision radius, and the prior
outside the belief window (:mod:`common.model.neighbours`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.errors import ModelError
from common.model.geometry import chebyshev, window
from common.model.neighbours import belief_radius, decision_radius, neighbour_sets, neighbour_sets_at
from common.model.policies import SearchGeometry, Team, expected_peak_choice, greedy_choice, lookahead_values


@st.composite
def scene(draw):
    """A grid, a prior, a searcher at ``v``, team mates near and far (beyond the decision radius)."""
    rs, rm, rt = draw(st.integers(1, 2)), draw(st.integers(1, 2)), draw(st.integers(1, 2))
    radius = decision_radius(policy="lookahead", sensing_radius=rs, searcher_mobility=rm, target_mobility=rt,
                             negotiation_rounds=0)
    rows, cols = draw(st.integers(4, 2 * radius + 8)), draw(st.integers(4, 2 * radius + 8))
    geo = SearchGeometry((rows, cols), rs, rm, rt)
    cells = st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1))
    v = draw(cells)
    others = draw(st.lists(cells, max_size=6))
    seed = draw(st.integers(0, 2**32 - 1))
    prior = np.random.default_rng(seed).choice([0.02, 0.3, 0.5, 0.7, 0.97], size=(rows, cols))
    n_types = draw(st.integers(1, 2))
    types = draw(st.lists(st.integers(0, n_types - 1), min_size=len(others) + 1, max_size=len(others) + 1))
    return geo, radius, prior, v, others, types, seed


def _values(geo, prior, v, others, types, seed, *, max_outcomes, origin=(0, 0)):
    team = Team.from_sensors({0: (0.9, 0.1), 1: (0.7, 0.2)})
    side = 2 * geo.target_mobility + 1
    pi = np.full((side, side), 1.0 / side**2)
    return lookahead_values(
        prior=prior, pi=pi, position=v, own_type=types[0], others=[(q, k) for q, k in zip(others, types[1:])],
        team=team, geo=geo, xi=0.5, max_outcomes=max_outcomes, mc_samples=16, rng=np.random.default_rng(seed),
        origin=origin,
    )


@settings(max_examples=150, deadline=None)
@given(scene(), st.sampled_from([4096, 8]))
def test_a_searcher_beyond_the_decision_radius_changes_nothing(case, max_outcomes):
    """``2 r_s + 2 r_ms + r_mt``: the values, exact or Monte Carlo (the draws too), are the same bits."""
    geo, radius, prior, v, others, types, seed = case
    near = [(q, k) for q, k in zip(others, types[1:]) if chebyshev(q, v) <= radius]
    values, mc = _values(geo, prior, v, others, types, seed, max_outcomes=max_outcomes)
    local, local_mc = _values(geo, prior, v, [q for q, _ in near], [types[0], *(k for _, k in near)], seed,
                              max_outcomes=max_outcomes)
    assert mc == local_mc
    assert np.array_equal(values, local)


@settings(max_examples=100, deadline=None)
@given(scene())
def test_the_belief_window_holds_everything_the_decision_reads(case):
    geo, _, prior, v, others, types, seed = case
    r_b = belief_radius(policy="lookahead", sensing_radius=geo.sensing_radius, searcher_mobility=geo.searcher_mobility,
                        target_mobility=geo.target_mobility)
    rows, cols = window(v, r_b, geo.shape)
    part = prior[rows, cols].copy()
    whole, _ = _values(geo, prior, v, others, types, seed, max_outcomes=8)
    windowed, _ = _values(geo, part, v, others, types, seed, max_outcomes=8, origin=(rows.start, cols.start))
    assert np.array_equal(whole, windowed)
    g_rows, g_cols = window(v, geo.sensing_radius + geo.searcher_mobility, geo.shape)
    assert greedy_choice(prior=prior[g_rows, g_cols], position=v, geo=geo, origin=(g_rows.start, g_cols.start)) == \
        greedy_choice(prior=prior, position=v, geo=geo)
    assert expected_peak_choice(prior=prior[g_rows, g_cols], position=v, geo=geo, pd=0.8, pf=0.3,
                                origin=(g_rows.start, g_cols.start)) == \
        expected_peak_choice(prior=prior, position=v, geo=geo, pd=0.8, pf=0.3)


def test_a_window_too_small_is_refused():
    geo = SearchGeometry((12, 12), 1, 1, 1)
    prior = np.full((12, 12), 0.5)
    with pytest.raises(ModelError, match="does not hold"):
        _values(geo, prior[2:9, 2:9], (5, 5), [], [0], 0, max_outcomes=8, origin=(2, 2))


def test_neighbour_sets_are_symmetric_and_widen_with_the_age_of_a_position():
    known = {0: (4, (0, 0)), 1: (4, (0, 7)), 2: (4, (0, 8)), 3: (2, (0, 12))}
    sets = neighbour_sets(known, horizon=4, radius=7, mobility=1)
    assert sets[0] == (1,) and sets[1] == (0, 2, 3) and sets[2] == (1, 3)  # 3: known 2 steps ago, +2
    assert all(i in sets[j] for i in sets for j in sets[i])
    assert neighbour_sets(known, horizon=5, radius=7, mobility=1)[0] == (1, 2)  # one step on: +1 each
    assert neighbour_sets(known, horizon=4, radius=None, mobility=1)[0] == (1, 2, 3)
    assert neighbour_sets(known, horizon=4, radius=-1, mobility=1)[0] == ()
    for radius in (7, None, -1):  # both horizons of a broadcast from one distance table: the same sets
        assert neighbour_sets_at(known, horizons=(4, 5), radius=radius, mobility=1) == tuple(
            neighbour_sets(known, horizon=h, radius=radius, mobility=1) for h in (4, 5))

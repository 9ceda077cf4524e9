"""Searcher and target policies on hand-made beliefs (behaviour through the public functions only)."""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest

from common.model.belief import bayes_update
from common.model.geometry import displacements, feasible_moves
from common.model.policies import (
    SearchGeometry,
    Team,
    expected_peak,
    expected_peak_choice,
    greedy_choice,
    inertia_mode,
    lookahead_values,
    max_coverage_choice,
    max_distance_target_move,
    random_target_move,
)
from common.model.strategies import uniform_strategy

GEO5 = SearchGeometry((5, 5), 1, 1, 1)
GEO7 = SearchGeometry((7, 7), 1, 1, 1)


def test_fixed_move_order():
    assert displacements(1) == ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 0), (0, 1), (1, -1), (1, 0), (1, 1))
    assert feasible_moves((0, 0), 1, (5, 5)) == ((0, 0), (0, 1), (1, 0), (1, 1))
    assert feasible_moves((0, 0), 1, (1, 1)) == ((0, 0),)


# ---------------------------------------------------------------- inertia / epsilon-greedy

def test_inertia_mode_frequencies():
    rng = np.random.default_rng(2024)
    n, beta, epsilon = 10_000, 0.2, 0.05
    draws = [inertia_mode(rng, beta=beta, epsilon=epsilon, n_moves=9) for _ in range(n)]
    modes = Counter(mode for mode, _ in draws)
    # Expected: stay 0.2, explore 0.8 * 0.05 = 0.04, greedy 0.76; bounds are ~5 standard deviations.
    assert abs(modes["stay"] / n - beta) < 0.02
    assert abs(modes["explore"] / n - (1 - beta) * epsilon) < 0.01
    assert abs(modes["greedy"] / n - (1 - beta) * (1 - epsilon)) < 0.022
    assert all(k == -1 for mode, k in draws if mode != "explore")
    explored = Counter(k for mode, k in draws if mode == "explore")
    assert set(explored) == set(range(9))  # ~44 draws each: every move appears
    assert max(explored.values()) < 3 * min(explored.values())


def test_inertia_mode_extremes():
    rng = np.random.default_rng(0)
    assert all(inertia_mode(rng, beta=1.0, epsilon=1.0, n_moves=4) == ("stay", -1) for _ in range(200))
    assert all(inertia_mode(rng, beta=0.0, epsilon=0.0, n_moves=4) == ("greedy", -1) for _ in range(200))
    explore = [inertia_mode(rng, beta=0.0, epsilon=1.0, n_moves=4) for _ in range(400)]
    assert {mode for mode, _ in explore} == {"explore"} and {k for _, k in explore} == {0, 1, 2, 3}


# ---------------------------------------------------------------- greedy and max_coverage baselines

def test_greedy_moves_toward_the_highest_belief():
    prior = np.full((5, 5), 0.1)
    prior[4, 4] = 0.9  # only the move to (3, 3) covers it
    assert feasible_moves((2, 2), 1, (5, 5))[greedy_choice(prior=prior, position=(2, 2), geo=GEO5)] == (3, 3)


def test_greedy_ties_by_sum_then_move_order():
    prior = np.full((5, 5), 0.1)
    prior[0, 0] = prior[4, 4] = 0.9  # (1, 1) and (3, 3) both see 0.9 with the same sum
    moves = feasible_moves((2, 2), 1, (5, 5))
    assert moves[greedy_choice(prior=prior, position=(2, 2), geo=GEO5)] == (1, 1)  # first in move order
    prior[4, 3] = 0.2  # now (3, 3) has the larger sum
    assert moves[greedy_choice(prior=prior, position=(2, 2), geo=GEO5)] == (3, 3)
    flat = np.full((5, 5), 0.5)
    assert greedy_choice(prior=flat, position=(2, 2), geo=GEO5) == 0  # all equal: the first move
    # At the corner the clipped coverages differ in size: (1, 1) sees 9 cells, the largest sum.
    assert feasible_moves((0, 0), 1, (5, 5))[greedy_choice(prior=flat, position=(0, 0), geo=GEO5)] == (1, 1)


def test_max_coverage_avoids_the_others_and_past_coverage():
    moves = feasible_moves((3, 3), 1, (7, 7))
    never = np.zeros((7, 7), dtype=np.int64)
    # A neighbour at (3, 5) covers columns 4-6; every move to column 2 covers 9 free cells.
    k = max_coverage_choice(position=(3, 3), others=[(3, 5)], covered_so_far=never, geo=GEO7)
    assert moves[k] == (2, 2)  # first of the three in move order
    seen = never.copy()
    seen[1, 1] = 5  # (2, 2) covers row 1: the least covered of the three is now (3, 2)
    k = max_coverage_choice(position=(3, 3), others=[(3, 5)], covered_so_far=seen, geo=GEO7)
    assert moves[k] == (3, 2)
    # No neighbours: all interior moves cover 9 free cells; past coverage decides.
    seen = np.ones((7, 7), dtype=np.int64)
    seen[5:, 4:] = 0
    k = max_coverage_choice(position=(3, 3), others=[], covered_so_far=seen, geo=GEO7)
    assert moves[k] == (4, 4)


# ---------------------------------------------------------------- target baselines

def test_max_distance_maximises_the_minimum_distance():
    rng = np.random.default_rng(0)
    assert max_distance_target_move((2, 2), 1, (5, 5), [(0, 0)], rng) == (3, 3)
    # Two searchers in opposite corners: (1, 3) and (3, 1) both keep distance 3.
    picks = Counter(max_distance_target_move((2, 2), 1, (5, 5), [(0, 0), (4, 4)], rng) for _ in range(200))
    assert set(picks) == {(1, 3), (3, 1)}


def test_random_target_stays_feasible_and_uses_every_move():
    rng = np.random.default_rng(0)
    for position in [(0, 0), (0, 2), (2, 2), (4, 4)]:
        moves = feasible_moves(position, 1, (5, 5))
        picks = Counter(random_target_move(position, 1, (5, 5), rng) for _ in range(50 * len(moves)))
        assert set(picks) == set(moves)
    assert random_target_move((0, 0), 1, (1, 1), rng) == (0, 0)


# ---------------------------------------------------------------- lookahead (behaviour only)

@pytest.mark.parametrize("xi", [0.0, 0.5])
@pytest.mark.parametrize("sensor", [(0.8, 0.1), (0.9, 0.0)])
def test_lookahead_prefers_uncertainty_over_a_known_empty_area(xi, sensor):
    # Columns 0-2 are uncertain (0.5), columns 3-6 known empty (0). The searcher at (3, 3)
    # should move west, toward the uncertainty.
    prior = np.zeros((7, 7))
    prior[:, :3] = 0.5
    team = Team.from_sensors({0: sensor})
    values, used_mc = lookahead_values(
        prior=prior, pi=uniform_strategy(1), position=(3, 3), own_type=0, others=[], team=team, geo=GEO7,
        xi=xi, max_outcomes=4096, mc_samples=64, rng=np.random.default_rng(0),
    )
    moves = feasible_moves((3, 3), 1, (7, 7))
    assert values.shape == (len(moves),) and np.all(np.isfinite(values))
    assert moves[int(np.argmin(values))][1] == 2
    west = [v for v, m in zip(values, moves) if m[1] == 2]
    east = [v for v, m in zip(values, moves) if m[1] == 4]
    assert max(west) < min(east)


def test_lookahead_avoids_a_neighbours_coverage():
    # Uniform uncertainty; a neighbour already covers the cells east of the searcher.
    prior = np.full((7, 7), 0.5)
    team = Team.from_sensors({0: (0.8, 0.1), 1: (0.8, 0.1)})
    values, _ = lookahead_values(
        prior=prior, pi=uniform_strategy(1), position=(3, 3), own_type=0, others=[((3, 5), 0)], team=team,
        geo=GEO7, xi=0.0, max_outcomes=4096, mc_samples=64, rng=np.random.default_rng(0),
    )
    moves = feasible_moves((3, 3), 1, (7, 7))
    assert moves[int(np.argmin(values))][1] == 2


@pytest.mark.parametrize("xi", [0.0, 0.5])
@pytest.mark.parametrize(("corner", "inward"), [((0, 0), (1, 1)), ((6, 6), (5, 5)), ((0, 6), (1, 5))])
def test_lookahead_leaves_a_corner_on_a_flat_belief(xi, corner, inward):
    # From a corner only the diagonal move covers a full 3 x 3 square of uncertain cells.
    team = Team.from_sensors({0: (0.8, 0.1)})
    values, _ = lookahead_values(
        prior=np.full((7, 7), 0.5), pi=uniform_strategy(1), position=corner, own_type=0, others=[], team=team,
        geo=GEO7, xi=xi, max_outcomes=4096, mc_samples=64, rng=np.random.default_rng(0),
    )
    assert feasible_moves(corner, 1, (7, 7))[int(np.argmin(values))] == inward


def test_expected_peak_is_the_mean_of_the_max_over_every_joint_outcome():
    """``E[max_a b~_a]`` by enumerating the 2^k outcomes of the covered cells' reports (independent under the
    per-cell Bernoulli belief) equals the product-of-CDFs form, ties and an uncovered floor included."""
    rng = np.random.default_rng(3)
    for pd, pf in ((0.8, 0.3), (0.95, 0.02), (1.0, 0.0), (0.6, 0.2)):
        prior = rng.random((4, 4))
        prior[0, 0] = prior[0, 1]  # a tie
        covered = np.zeros((4, 4), dtype=bool)
        covered[1:4, 0:3] = True
        cells = prior[covered].tolist()
        want = 0.0
        for outcome in itertools.product((0, 1), repeat=len(cells)):
            prob, post = 1.0, prior.copy()
            for (r, c), b, o in zip(np.argwhere(covered), cells, outcome):
                p1 = pd * b + pf * (1 - b)
                prob *= p1 if o else 1 - p1
                post[r, c] = bayes_update(b, o, pd=pd, pf=pf)  # the model's own eq_posterior, not a copy of it
            want += prob * post.max()
        assert expected_peak(prior, covered, pd=pd, pf=pf) == pytest.approx(want, rel=1e-12)


def test_expected_peak_searcher_goes_where_a_report_can_raise_the_peak():
    """Greedy reads the largest prior; the expected-peak searcher the largest expected posterior peak, which a
    cell just below an uncovered peak can give (a positive report lifts it past the peak) and the peak cannot."""
    geo = SearchGeometry(shape=(1, 7), sensing_radius=0, searcher_mobility=1, target_mobility=1)
    prior = np.array([[0.0, 0.0, 0.6, 0.0, 0.55, 0.0, 0.0]])
    moves = feasible_moves((0, 3), 1, (1, 7))
    assert moves[greedy_choice(prior=prior, position=(0, 3), geo=geo)] == (0, 2)
    assert moves[expected_peak_choice(prior=prior, position=(0, 3), geo=geo, pd=0.8, pf=0.1)] == (0, 4)

"""The prediction T(b~, pi) (eq_transition): hand-computed small grids, windows, stacks, and Lemma target's limits."""

from __future__ import annotations

import numpy as np
import pytest

from common.model.belief import move_normaliser, total_entropy, transition
from common.model.strategies import strategy_family, uniform_strategy

UNIFORM = uniform_strategy(1)


def point(shape, cell, value=1.0):
    b = np.zeros(shape)
    b[cell] = value
    return b


def test_move_normaliser_on_3x3():
    # Feasible moves of the uniform walk: 4 at a corner, 6 on an edge, 9 inside.
    z = move_normaliser(UNIFORM, (3, 3))
    np.testing.assert_allclose(z, [[4 / 9, 6 / 9, 4 / 9], [6 / 9, 1, 6 / 9], [4 / 9, 6 / 9, 4 / 9]], rtol=1e-14)


def test_uniform_walk_on_3x3_with_boundary_renormalisation():
    # From a corner the target moves to each of its 4 feasible cells w.p. 1/4.
    np.testing.assert_allclose(transition(point((3, 3), (0, 0)), UNIFORM), [[0.25, 0.25, 0], [0.25, 0.25, 0], [0, 0, 0]])
    # From an edge: 6 cells w.p. 1/6.
    np.testing.assert_allclose(transition(point((3, 3), (0, 1)), UNIFORM), [[1 / 6] * 3, [1 / 6] * 3, [0, 0, 0]])
    # From the centre: every cell w.p. 1/9.
    np.testing.assert_allclose(transition(point((3, 3), (1, 1)), UNIFORM), np.full((3, 3), 1 / 9))
    # A mixed belief: 0.2 in the corner, 0.5 in the centre (linear superposition).
    b = point((3, 3), (0, 0), 0.2) + point((3, 3), (1, 1), 0.5)
    c = 0.5 / 9
    np.testing.assert_allclose(
        transition(b, UNIFORM), [[0.05 + c, 0.05 + c, c], [0.05 + c, 0.05 + c, c], [c, c, c]], rtol=1e-13
    )


def test_lazy_walk_renormalised_at_the_corner():
    # Stay 0.5, each of the 8 moves 1/16. At a corner Z = 0.5 + 3/16 = 11/16:
    # stay 8/11, each of the 3 feasible moves 1/11.
    names, pis = strategy_family(1)
    lazy = pis[names.index("lazy0.5")]
    np.testing.assert_allclose(
        transition(point((3, 3), (0, 0)), lazy), [[8 / 11, 1 / 11, 0], [1 / 11, 1 / 11, 0], [0, 0, 0]], rtol=1e-13
    )


def test_displacement_layout_and_no_feasible_move():
    # pi[dr + r][dc + r]: all mass on (dr, dc) = (1, 0), i.e. one row down.
    south = np.zeros((3, 3))
    south[2, 1] = 1.0
    np.testing.assert_array_equal(transition(point((3, 3), (0, 1)), south), point((3, 3), (1, 1)))
    # In the last row no move of positive probability is feasible: the target stays.
    np.testing.assert_array_equal(transition(point((3, 3), (2, 1), 0.7), south), point((3, 3), (2, 1), 0.7))
    east = np.zeros((3, 3))
    east[1, 2] = 1.0
    np.testing.assert_array_equal(transition(point((3, 3), (1, 0)), east), point((3, 3), (1, 1)))


def test_lemma_target_fails_at_the_border():
    """The documented counterexample: the flat 0.5 belief has maximal entropy, and the
    renormalised walk is not doubly stochastic at the border, so prediction *lowers* it."""
    flat = np.full((5, 5), 0.5)
    predicted = transition(flat, UNIFORM)
    # Corner (0, 0): 0.5 * (1/4 from itself + 1/6 from each of 2 edge cells + 1/9 from (1, 1)).
    assert predicted[0, 0] == pytest.approx(0.5 * (1 / 4 + 2 / 6 + 1 / 9), rel=1e-13)  # 0.347...
    # Edge (0, 2): 3 edge sources (1/6 each) and 3 interior ones (1/9 each).
    assert predicted[0, 2] == pytest.approx(0.5 * (3 / 6 + 3 / 9), rel=1e-13)
    # (1, 1): the corner, 4 edge cells and 4 interior cells feed it: more than one unit of weight.
    assert predicted[1, 1] == pytest.approx(0.5 * (1 / 4 + 4 / 6 + 4 / 9), rel=1e-13)
    assert predicted.sum() == pytest.approx(flat.sum(), rel=1e-13)  # the sum is kept (no cap hit)
    assert total_entropy(predicted) < total_entropy(flat) - 0.5  # 24.18 < 25 bits


def test_prediction_is_capped_at_one():
    # All ones on 3x3: the centre receives 4 * 1/4 + 4 * 1/6 + 1/9 > 1 and is capped.
    predicted = transition(np.ones((3, 3)), UNIFORM)
    assert predicted[1, 1] == 1.0
    assert predicted[0, 0] == pytest.approx(1 / 4 + 2 / 6 + 1 / 9, rel=1e-13)  # 25/36
    # Edge (0, 1): 2 corners (1/4), 3 edge cells (1/6), the centre (1/9): 10/9, capped.
    assert predicted[0, 1] == 1.0
    assert predicted.max() <= 1.0
    assert predicted.sum() < 9.0  # capping loses mass


def test_stacked_strategies_equal_one_at_a_time():
    rng = np.random.default_rng(3)
    post = rng.random((4, 6))
    names, pis = strategy_family(1)
    stacked = transition(post, pis)
    assert stacked.shape == (len(names), 4, 6)
    for k in range(len(names)):
        np.testing.assert_array_equal(stacked[k], transition(post, pis[k]))
    # A stack of posteriors with one strategy, and both stacked at once.
    posts = rng.random((3, 4, 6))
    one = transition(posts, pis[5])
    for n in range(3):
        np.testing.assert_array_equal(one[n], transition(posts[n], pis[5]))
    both = transition(posts, pis[:4])
    assert both.shape == (4, 3, 4, 6)
    for k in range(4):
        for n in range(3):
            np.testing.assert_allclose(both[k, n], transition(posts[n], pis[k]), rtol=1e-15)

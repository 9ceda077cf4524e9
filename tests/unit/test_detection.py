"""The alpha-detection rule (Definition detection threshold): edge cases."""

from __future__ import annotations

import math

import numpy as np

from common.model.belief import entropy
from common.model.detection import (
    argmax_cell,
    delta_for_alpha,
    detection,
    peak_cell,
    prediction_weights,
    rule_statistic,
    sensors_to_detect,
)
from common.model.strategies import strategy_family


def grid(fill: float, cells: dict, shape=(4, 4)) -> np.ndarray:
    b = np.full(shape, fill)
    for cell, value in cells.items():
        b[cell] = value
    return b


def test_clear_detection():
    b = grid(0.001, {(2, 3): 0.999})
    assert detection(b, 0.4) == (True, (2, 3))
    assert peak_cell(b) == (2, 3)


def test_all_low_belief_is_not_a_detection():
    # Entropy is low everywhere, but no cell is above 0.5.
    b = grid(0.01, {(1, 1): 0.2})
    assert float(entropy(b).max()) < 0.8
    assert detection(b, 0.8) == (False, None)
    assert peak_cell(b) is None


def test_two_cells_above_half_is_not_a_detection():
    b = grid(0.0, {(0, 0): 0.999, (3, 3): 0.999})
    assert detection(b, 0.5) == (False, None)


def test_one_peak_but_another_cell_too_uncertain():
    b = grid(0.001, {(0, 0): 0.999, (2, 2): 0.3})  # h(0.3) = 0.881 > alpha
    assert detection(b, 0.4) == (False, None)
    assert detection(b, 0.9) == (True, (0, 0))


def test_exactly_at_alpha_is_a_detection():
    b = grid(0.0, {(1, 2): 1.0, (3, 0): 0.05})
    alpha = float(entropy(0.05))  # the largest cell entropy, exactly
    assert detection(b, alpha) == (True, (1, 2))
    assert detection(b, float(np.nextafter(alpha, 0.0))) == (False, None)


def test_exactly_half_is_not_above_half():
    assert detection(grid(0.0, {(0, 0): 0.5}), 1.0) == (False, None)
    b = grid(0.0, {(0, 0): 0.5, (1, 1): 1.0})
    assert detection(b, 1.0) == (True, (1, 1))


def test_beliefs_at_exactly_zero_and_one():
    assert detection(grid(0.0, {(3, 1): 1.0}), 1e-9) == (True, (3, 1))
    assert detection(np.zeros((3, 3)), 0.4) == (False, None)
    assert detection(np.ones((3, 3)), 0.4) == (False, None)
    assert detection(np.ones((1, 1)), 0.4) == (True, (0, 0))
    assert detection(np.zeros((1, 1)), 0.4) == (False, None)


def test_argmax_ties_go_to_the_first_cell_in_row_major_order():
    b = grid(0.1, {(1, 3): 0.7, (2, 0): 0.7})
    assert argmax_cell(b) == (1, 3)
    assert peak_cell(b) == (1, 3)


# ---- the readings of the rule (config key detection_rule)

def test_the_three_rules_on_hand_computed_beliefs():
    # peak 0.9 (h = 0.469), 15 cells at 0.01 (h = 0.0808 each): max 0.469, non-peak max 0.0808, total 1.68
    b = grid(0.01, {(1, 2): 0.9})
    h = entropy(b)
    assert np.isclose(h.max(), 0.4690, atol=1e-4) and np.isclose(h.sum(), 0.4690 + 15 * 0.0808, atol=1e-3)
    assert detection(b, 0.4, rule="max_cell") == (False, None)  # the peak itself is too uncertain
    assert detection(b, 0.4, rule="non_peak") == (True, (1, 2))  # every other cell is within alpha
    assert detection(b, 0.4, rule="total") == (False, None)
    assert detection(b, 1.7, rule="total") == (True, (1, 2))
    assert detection(b, 1.6, rule="total") == (False, None)


def test_every_rule_needs_exactly_one_cell_above_half():
    two = grid(0.0, {(0, 0): 0.999, (3, 3): 0.999})
    none = grid(0.001, {})
    for rule in ("max_cell", "total", "non_peak"):
        assert detection(two, 100.0, rule=rule) == (False, None)
        assert detection(none, 100.0, rule=rule) == (False, None)


def test_total_implies_max_cell_implies_non_peak():
    rng = np.random.default_rng(0)
    for _ in range(300):
        b = rng.random((3, 4)) ** 4
        b[tuple(rng.integers(0, 3, 1)) + tuple(rng.integers(0, 4, 1))] = 0.5 + 0.5 * rng.random()
        alpha = float(rng.uniform(0.05, 2.0))
        total, max_cell, non_peak = (detection(b, alpha, rule=r)[0] for r in ("total", "max_cell", "non_peak"))
        assert (not total or max_cell) and (not max_cell or non_peak)


def test_a_single_cell_grid_has_no_other_cell():
    assert detection(np.full((1, 1), 0.6), 0.01, rule="non_peak") == (True, (0, 0))
    assert detection(np.full((1, 1), 0.6), 0.01, rule="max_cell") == (False, None)


# ---- the one-fusion test behind E2 (sensors_to_detect)

def test_prediction_weights_of_the_uniform_walk_and_a_lazy_walk():
    names, pis = strategy_family(1)
    w = prediction_weights(pis[names.index("uniform")], (5, 5))
    assert np.allclose([w[0, 0], w[4, 4], w[0, 2], w[2, 0], w[2, 2]], [1 / 4, 1 / 4, 1 / 6, 1 / 6, 1 / 9])
    lazy = prediction_weights(pis[names.index("lazy0.5")], (5, 5))
    assert np.isclose(lazy[2, 2], 0.5) and np.isclose(lazy[0, 0], 0.5 / (0.5 + 3 * 0.5 / 8))


def test_sensors_to_detect_by_hand():
    delta = delta_for_alpha(0.4)  # 0.0794
    for weight, expected in ((1 / 4, 3.6188), (1 / 6, 4.1396), (1 / 9, 4.6188)):
        lam = sensors_to_detect(pd=0.8, pf=0.3, alpha=0.4, weight=weight)
        assert math.isclose(lam, expected, abs_tol=1e-3)
        # lam reports from the prior w land exactly at 1 - delta
        odds = weight / (1 - weight) * (0.8 / 0.3) ** lam
        assert math.isclose(odds / (1 + odds), 1 - delta, rel_tol=1e-9)
    assert sensors_to_detect(pd=0.8, pf=0.0, alpha=0.4, weight=0.1) == 1.0
    assert sensors_to_detect(pd=0.3, pf=0.3, alpha=0.4, weight=0.1) == math.inf
    assert sensors_to_detect(pd=0.8, pf=0.3, alpha=0.4, weight=1.0) == 0.0
    assert sensors_to_detect(pd=0.8, pf=0.3, alpha=0.4, weight=0.0) == math.inf  # lazy0 keeps nothing on a cell


def test_rule_statistics_by_hand():
    post = grid(0.01, {(1, 2): 0.97, (3, 3): 0.2})
    h = entropy(post)
    assert rule_statistic(post, rule="max_cell") == ((1, 2), float(h[3, 3]))  # 0.2 is the most uncertain cell
    assert rule_statistic(post, rule="total") == ((1, 2), float(h.sum()))
    assert rule_statistic(post, rule="non_peak") == ((1, 2), float(h[3, 3]))
    assert rule_statistic(grid(0.01, {(0, 0): 0.8, (1, 1): 0.9}), rule="max_cell") == (None, math.inf)

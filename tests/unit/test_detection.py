"""The alpha-detection rule (Definition detection threshold): edge cases."""

from __future__ import annotations

import numpy as np

from common.model.belief import entropy
from common.model.detection import argmax_cell, detection, peak_cell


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

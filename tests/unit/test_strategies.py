"""The target's strategy family and `sample_move` (the move the prediction T assumes)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from common.model.belief import transition
from common.model.strategies import sample_move, strategy_family, uniform_strategy


def test_family():
    names, pis = strategy_family(1)
    assert len(names) == len(set(names)) == 21 and pis.shape == (21, 3, 3)
    assert names[0] == "uniform" and {"lazy0", "lazy0.25", "lazy0.5", "lazy0.75"} <= set(names)
    assert np.all(pis >= 0)
    np.testing.assert_allclose(pis.sum(axis=(1, 2)), 1.0, rtol=1e-14)
    # drift N at 0.8: 0.8 + 0.2 / 9 on (dr, dc) = (-1, 0), 0.2 / 9 elsewhere.
    north = pis[names.index("driftN0.8")]
    assert north[0, 1] == pytest.approx(0.8 + 0.2 / 9) and north[2, 2] == pytest.approx(0.2 / 9)
    assert pis[names.index("lazy0.75")][1, 1] == 0.75
    assert not pis.flags.writeable
    names2, pis2 = strategy_family(2)
    assert len(names2) == 21 and pis2.shape == (21, 5, 5)
    assert pis2[names2.index("driftE0.4")][2, 4] == pytest.approx(0.4 + 0.6 / 25)  # the full-mobility step
    names0, pis0 = strategy_family(0)
    assert names0 == ("uniform",) and pis0.shape == (1, 1, 1)


def test_sample_move_follows_the_renormalised_strategy():
    """The target moves the way the prediction T models it: pi restricted to feasible moves, renormalised."""
    names, pis = strategy_family(1)
    lazy = pis[names.index("lazy0.5")]
    rng = np.random.default_rng(7)
    n = 10_000
    counts = Counter(sample_move(lazy, (0, 0), (4, 4), rng) for _ in range(n))
    start = np.zeros((4, 4))
    start[0, 0] = 1.0
    expected = transition(start, lazy)  # 8/11 stay, 1/11 to each of 3 neighbours
    assert set(counts) == {(0, 0), (0, 1), (1, 0), (1, 1)}
    for cell, k in counts.items():
        p = expected[cell]
        assert abs(k / n - p) < 5 * np.sqrt(p * (1 - p) / n)


def test_sample_move_without_feasible_moves_stays():
    south = np.zeros((3, 3))
    south[2, 1] = 1.0
    rng = np.random.default_rng(0)
    assert sample_move(south, (2, 0), (3, 3), rng) == (2, 0)
    assert sample_move(south, (0, 0), (3, 3), rng) == (1, 0)
    assert sample_move(uniform_strategy(0), (0, 0), (1, 1), rng) == (0, 0)

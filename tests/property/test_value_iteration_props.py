"""Value iteration (eq_target_bellman) converges to a Bellman fixed point for any table."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from common.model.target_learning import value_iteration


@given(
    points=st.integers(2, 12),
    strategies=st.integers(1, 5),
    xi=st.floats(0.0, 0.95),
    seed=st.integers(0, 2**32 - 1),
)
def test_value_iteration_converges_to_the_bellman_fixed_point(points, strategies, xi, seed):
    rng = np.random.default_rng(seed)
    grid = np.linspace(0.0, 1.0, points)
    reward = rng.uniform(-10.0, 0.0, (points, strategies))
    next_mean = rng.uniform(0.0, 1.0, (points, strategies))
    tolerance = 1e-10
    value, iterations = value_iteration(grid, reward, next_mean, xi=xi, tolerance=tolerance, max_iterations=10_000)
    assert iterations < 10_000
    backed_up = np.max(reward + xi * np.interp(next_mean, grid, value), axis=1)
    # The last change was below tolerance, so the Bellman residual is below xi * tolerance,
    # and the distance to the fixed point below xi / (1 - xi) * tolerance.
    assert np.max(np.abs(backed_up - value)) <= xi * tolerance + 1e-12
    # Values are bounded by the rewards: min R / (1 - xi) <= V <= max R / (1 - xi).
    slack = tolerance / (1 - xi) + 1e-9
    assert np.all(value >= reward.min() / (1 - xi) - slack) and np.all(value <= reward.max() / (1 - xi) + slack)

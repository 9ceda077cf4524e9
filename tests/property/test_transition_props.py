"""Properties of the prediction: stacks equal one at a time; bounds."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from common.model.belief import transition
from common.model.strategies import strategy_family


@given(radius=st.integers(0, 2), shape=st.tuples(st.integers(1, 7), st.integers(1, 7)), seed=st.integers(0, 2**32 - 1))
def test_stacked_strategies_and_bounds(radius, shape, seed):
    post = np.random.default_rng(seed).random(shape)
    names, pis = strategy_family(radius)
    stacked = transition(post, pis)
    for k in range(len(names)):
        single = transition(post, pis[k])
        np.testing.assert_array_equal(stacked[k], single)
        assert np.all((single >= 0) & (single <= 1))
        # Every belief unit goes somewhere on the grid; only the cap at 1 can lose some.
        assert single.sum() <= post.sum() * (1 + 1e-12)
        if single.max() < 1.0:
            np.testing.assert_allclose(single.sum(), post.sum(), rtol=1e-12)

"""Properties of the prediction: window form equals the full grid; stacks equal one at a time; bounds."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from common.belief import move_normaliser, move_normaliser_region, transition, transition_window
from common.strategies import strategy_family


@given(
    radius=st.integers(0, 2),
    shape=st.tuples(st.integers(1, 8), st.integers(1, 8)),
    batch=st.integers(0, 3),
    data=st.data(),
)
def test_transition_window_equals_slice(radius, shape, batch, data):
    rows, cols = shape
    r0 = data.draw(st.integers(0, rows - 1))
    r1 = data.draw(st.integers(r0 + 1, rows))
    c0 = data.draw(st.integers(0, cols - 1))
    c1 = data.draw(st.integers(c0 + 1, cols))
    names, pis = strategy_family(radius)
    pi = pis[data.draw(st.integers(0, len(names) - 1))]
    seed = data.draw(st.integers(0, 2**32 - 1))
    post = np.random.default_rng(seed).random(((batch,) if batch else ()) + shape)
    rr = slice(max(0, r0 - radius), min(rows, r1 + radius))
    rc = slice(max(0, c0 - radius), min(cols, c1 + radius))
    z = move_normaliser_region(pi, shape, rr, rc)
    np.testing.assert_allclose(z, move_normaliser(pi, shape)[rr, rc], rtol=1e-13, atol=1e-15)
    out = transition_window(post[..., rr, rc], pi, z, offset=(r0 - rr.start, c0 - rc.start), size=(r1 - r0, c1 - c0))
    np.testing.assert_allclose(out, transition(post, pi)[..., r0:r1, c0:c1], rtol=1e-12, atol=1e-15)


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

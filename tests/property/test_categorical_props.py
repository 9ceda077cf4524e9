"""The categorical belief (common.model.categorical): Bayes over the target's cell, against brute force, and what
the Bernoulli belief cannot do (negative reports elsewhere raise the peak)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.model.belief import fuse_report, transition
from common.model.categorical import fuse_reports
from common.model.strategies import strategy_family

SHAPE = (4, 5)


def brute_force(q, reports, pd, pf):
    """``P(x | reports)`` by enumerating the target's cell ``x`` and multiplying every report's likelihood."""
    post = np.zeros(SHAPE)
    for x in np.ndindex(*SHAPE):
        like = 1.0
        for cells, bits in reports:
            for cell, o in zip(cells, bits):
                p1 = pd if cell == x else pf
                like *= p1 if o else 1.0 - p1
        post[x] = q[x] * like
    return post / post.sum() if post.sum() > 0 else q


@st.composite
def step(draw):
    weights = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=20, max_size=20))).reshape(SHAPE) + 1e-3
    q = weights / weights.sum()
    pd = draw(st.sampled_from([0.6, 0.8, 0.95, 1.0]))
    pf = draw(st.sampled_from([0.0, 0.02, 0.1, 0.3]))
    reports = []
    for _ in range(draw(st.integers(1, 3))):
        cells = draw(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 4)), min_size=1, max_size=6, unique=True))
        reports.append((cells, draw(st.lists(st.integers(0, 1), min_size=len(cells), max_size=len(cells)))))
    return q, reports, pd, pf


@settings(max_examples=200)
@given(step())
def test_fusion_is_bayes_over_the_target_cell(case):
    q, reports, pd, pf = case
    out = fuse_reports(q, reports, pd=pd, pf=pf)
    assert out.sum() == pytest.approx(1.0, abs=1e-12) and np.all(out >= 0.0)
    np.testing.assert_allclose(out, brute_force(q, reports, pd, pf), rtol=1e-9, atol=1e-15)
    # the order of the searchers' reports does not matter
    np.testing.assert_allclose(fuse_reports(q, reports[::-1], pd=pd, pf=pf), out, rtol=1e-9, atol=1e-15)


def test_negative_reports_elsewhere_raise_the_peak():
    q = np.full(SHAPE, 0.5 / 19)
    q[1, 1] = 0.5
    elsewhere = [((0, 3), (0, 4), (1, 3), (1, 4)), (0, 0, 0, 0)]
    out = fuse_reports(q, [elsewhere], pd=0.8, pf=0.3)
    assert out[1, 1] > 0.5  # the categorical belief moves the mass onto the peak
    bernoulli = fuse_report(q, list(elsewhere[0]), list(elsewhere[1]), pd=0.8, pf=0.3)
    assert bernoulli[1, 1] == q[1, 1]  # the per-cell Bernoulli belief cannot


def test_a_certain_positive_puts_all_mass_there():
    q = np.full(SHAPE, 1 / 20)
    out = fuse_reports(q, [([(2, 2), (2, 3)], [1, 0])], pd=0.9, pf=0.0)
    assert out[2, 2] == 1.0 and out.sum() == 1.0
    # reports impossible under the belief leave it unchanged
    q0 = np.zeros(SHAPE)
    q0[0, 0] = 1.0
    assert np.array_equal(fuse_reports(q0, [([(3, 3)], [1])], pd=0.9, pf=0.0), q0)


@given(st.integers(0, 20), st.lists(st.floats(0.0, 1.0), min_size=20, max_size=20))
def test_the_prediction_keeps_a_distribution_one(k, weights):
    names, pis = strategy_family(1)
    q = np.array(weights).reshape(SHAPE) + 1e-6
    q /= q.sum()
    out = transition(q, pis[k % len(pis)])  # the cap at 1 never acts on a distribution
    assert out.sum() == pytest.approx(1.0, abs=1e-12) and np.all(out >= 0.0)

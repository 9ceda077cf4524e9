"""Properties of Bayes fusion: the count form equals reports one by one, and fusion order is irrelevant."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from common.model.belief import bayes_counts, bayes_update, fuse_report, posterior


@st.composite
def belief_value(draw):
    """A cell belief: exactly 0 or 1, or at least 1e-3 away from both (see :func:`sensor`)."""
    return draw(st.one_of(st.sampled_from([0.0, 1.0]), st.floats(1e-3, 1.0 - 1e-3)))


@st.composite
def sensor(draw):
    """``(p_d, p_f)`` with ``0 <= p_f < p_d <= 1`` (Assumption), including the edge values 0 and 1.

    Floating point, not the model, limits what the one-report-at-a-time form can
    match: once a run of reports rounds a belief to exactly 1.0 (or 0.0), a later
    *conclusive* report (a negative with p_d = 1, a positive with p_f = 0) is a
    0/0 and leaves it there, while the count form, which multiplies the
    likelihoods first, moves it to 0 (or 1). So a sensor is either exact at an
    edge (p_f = 0, p_d = 1) or at most a factor 100 informative per report
    (0.01 <= p_f, p_d <= 0.99), and beliefs keep 1e-3 from the edges: six reports
    then keep ``1 - b`` above 1e-15, clear of rounding.
    """
    pf = draw(st.one_of(st.just(0.0), st.floats(0.01, 0.98)))
    pd = draw(st.one_of(st.just(1.0), st.floats(max(pf, 0.01), 0.99, exclude_min=True)))
    assume(pf < pd)
    return pd, pf


def close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


@given(b=belief_value(), s=sensor(), lam=st.integers(0, 6), data=st.data())
def test_count_form_equals_reports_one_by_one(b, s, lam, data):
    pd, pf = s
    k = data.draw(st.integers(0, lam))
    order = data.draw(st.permutations([1] * k + [0] * (lam - k)))
    l1 = pd**k * (1 - pd) ** (lam - k)
    l0 = pf**k * (1 - pf) ** (lam - k)
    # An outcome impossible under the belief (e.g. a positive and a negative with
    # p_d = 1, p_f = 0) has no posterior; both forms leave such cells alone, but
    # the one-by-one form may meet the 0/0 after a partial update. Skip those.
    assume(b * l1 + (1 - b) * l0 > 0)
    seq = np.float64(b)
    for o in order:
        seq = bayes_update(seq, o, pd=pd, pf=pf)
    assert close(float(bayes_counts(b, k, lam, pd=pd, pf=pf)), float(seq))


@given(b=belief_value(), reports=st.lists(st.tuples(sensor(), st.integers(0, 1)), min_size=1, max_size=5), data=st.data())
def test_heterogeneous_reports_multiply_likelihoods(b, reports, data):
    l1 = math.prod(pd if o else 1 - pd for (pd, _), o in reports)
    l0 = math.prod(pf if o else 1 - pf for (_, pf), o in reports)
    assume(b * l1 + (1 - b) * l0 > 0)
    order = data.draw(st.permutations(reports))
    seq = np.float64(b)
    for (pd, pf), o in order:
        seq = bayes_update(seq, o, pd=pd, pf=pf)
    assert close(float(posterior(b, l1, l0)), float(seq))


@given(
    shape=st.tuples(st.integers(1, 4), st.integers(1, 4)),
    n_reports=st.integers(1, 4),
    data=st.data(),
)
def test_fusing_searcher_reports_is_order_independent(shape, n_reports, data):
    rows, cols = shape
    belief = np.array(data.draw(st.lists(belief_value(), min_size=rows * cols, max_size=rows * cols))).reshape(shape)
    all_cells = [(r, c) for r in range(rows) for c in range(cols)]
    reports = []
    for _ in range(n_reports):
        cells = data.draw(st.lists(st.sampled_from(all_cells), min_size=1, max_size=len(all_cells), unique=True))
        bits = data.draw(st.lists(st.integers(0, 1), min_size=len(cells), max_size=len(cells)))
        reports.append((cells, bits, data.draw(sensor())))
    # Keep to outcomes possible under the belief (see the count-form test).
    l1 = np.ones(shape)
    l0 = np.ones(shape)
    for cells, bits, (pd, pf) in reports:
        for cell, o in zip(cells, bits):
            l1[cell] *= pd if o else 1 - pd
            l0[cell] *= pf if o else 1 - pf
    assume(np.all(belief * l1 + (1 - belief) * l0 > 0))

    def fuse(order):
        out = belief
        for cells, bits, (pd, pf) in order:
            out = fuse_report(out, cells, bits, pd=pd, pf=pf)
        return out

    forward = fuse(reports)
    backward = fuse(data.draw(st.permutations(reports)))
    np.testing.assert_allclose(forward, backward, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(forward, posterior(belief, l1, l0), rtol=1e-9, atol=1e-12)
    assert np.all((forward >= 0) & (forward <= 1))

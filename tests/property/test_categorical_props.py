"""The categorical belief (common.model.categorical): Bayes over the target's cell, against brute force, and what
the Bernoulli belief cannot do (negative reports elsewhere raise the peak)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.model.agents import ServerModel
from common.model.belief import fuse_report, transition
from common.model.categorical import fuse_reports, fuse_sensor_reports, fuse_step_in_place
from common.model.config import resolve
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


@settings(max_examples=200)
@given(step(), st.lists(st.sampled_from([(0.9, 0.0), (0.8, 0.1), (1.0, 0.3), (0.6, 0.2)]), min_size=3, max_size=3))
def test_the_fast_step_fusion_is_the_reference(case, sensors):
    """What the server runs (ratios on the covered cells, one normalisation) is the reference in logs, with every
    searcher's own sensor; the edges p_f = 0 and p_d = 1 exactly."""
    q, reports, _, _ = case
    with_sensors = [(cells, bits, *sensors[k]) for k, (cells, bits) in enumerate(reports)]
    fast = q.copy()
    fuse_step_in_place(fast, with_sensors)
    np.testing.assert_allclose(fast, fuse_sensor_reports(q, with_sensors), rtol=1e-9, atol=1e-15)
    assert fast.sum() == pytest.approx(1.0, abs=1e-12)


def test_the_fast_step_fusion_at_its_edges():
    q = np.full(SHAPE, 1 / 20)
    two_certain = [([(0, 0)], [1], 0.9, 0.0), ([(3, 4)], [1], 0.9, 0.0)]  # impossible: the prior is kept
    out = q.copy()
    fuse_step_in_place(out, two_certain)
    assert np.array_equal(out, q)
    huge = [([(1, 1)], [1], 0.9, 1e-310)] * 3  # a ratio that overflows: the reference in logs
    out = q.copy()
    fuse_step_in_place(out, huge)
    np.testing.assert_allclose(out, fuse_sensor_reports(q, huge), rtol=1e-9)
    assert out[1, 1] == pytest.approx(1.0)


def test_the_categorical_server_keeps_one_distribution():
    """The server under belief_model = categorical: b(0) uniform, every posterior and prediction summing to 1."""
    config = resolve(overrides=["grid=[5,5]", "belief_model=categorical", 'prediction="uniform"',
                                "searchers.count=2"])
    server = ServerModel(config=config, value=None)
    assert np.array_equal(server.prior, np.full((5, 5), 1 / 25))
    rng = np.random.default_rng(1)
    for t in range(20):
        reports = {0: ((1, 1), rng.integers(0, 2, 9).tolist()), 1: ((3, 3), None if t % 3 else [0] * 9)}
        record = server.step(t=t, reports=reports, target=(2, 2))
        assert np.sum(record["posterior"]) == pytest.approx(1.0, abs=1e-12)
        assert server.prior.sum() == pytest.approx(1.0, abs=1e-12)

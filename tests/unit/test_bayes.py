"""Bayes fusion (eq_posterior, Lemma homo_prob) against hand-computed numbers."""

from __future__ import annotations

import numpy as np
import pytest

from common.model.belief import bayes_counts, bayes_update, fuse_report, posterior


def test_single_report_hand_computed():
    # b = 0.5, p_d = 0.8, p_f = 0.1: p_pd = 0.45.
    # o = 1: 0.8 * 0.5 / 0.45 = 8/9; o = 0: 0.2 * 0.5 / 0.55 = 2/11.
    assert float(bayes_update(0.5, 1, pd=0.8, pf=0.1)) == pytest.approx(8 / 9, rel=1e-12)
    assert float(bayes_update(0.5, 0, pd=0.8, pf=0.1)) == pytest.approx(2 / 11, rel=1e-12)
    # b = 0.2, p_d = 0.9, p_f = 0.3: p_pd = 0.18 + 0.24 = 0.42.
    # o = 1: 0.18 / 0.42 = 3/7; o = 0: 0.1 * 0.2 / 0.58 = 1/29.
    assert float(bayes_update(0.2, 1, pd=0.9, pf=0.3)) == pytest.approx(3 / 7, rel=1e-12)
    assert float(bayes_update(0.2, 0, pd=0.9, pf=0.3)) == pytest.approx(1 / 29, rel=1e-12)


def test_two_negatives_hand_computed():
    # 2/11, then a second negative: 0.2 * (2/11) / (0.2 * 2/11 + 0.9 * 9/11) = 0.4 / 8.5.
    once = bayes_update(0.5, 0, pd=0.8, pf=0.1)
    twice = bayes_update(once, 0, pd=0.8, pf=0.1)
    assert float(twice) == pytest.approx(0.4 / 8.5, rel=1e-12)


def test_count_form_hand_computed():
    # lambda = 2, k = 1 at b = 0.5: L1 = 0.8 * 0.2 = 0.16, L0 = 0.1 * 0.9 = 0.09 -> 0.16 / 0.25.
    assert float(bayes_counts(0.5, 1, 2, pd=0.8, pf=0.1)) == pytest.approx(0.64, rel=1e-12)
    # k = 2 of 2: 0.64 * 0.5 / (0.32 + 0.005) = 0.32 / 0.325.
    assert float(bayes_counts(0.5, 2, 2, pd=0.8, pf=0.1)) == pytest.approx(0.32 / 0.325, rel=1e-12)
    # k = 0 of 3 at b = 0.3: L1 = 0.2^3 = 0.008, L0 = 0.9^3 = 0.729.
    expected = 0.3 * 0.008 / (0.3 * 0.008 + 0.7 * 0.729)
    assert float(bayes_counts(0.3, 0, 3, pd=0.8, pf=0.1)) == pytest.approx(expected, rel=1e-12)
    # lambda = 0 changes nothing.
    assert float(bayes_counts(0.3, 0, 0, pd=0.8, pf=0.1)) == pytest.approx(0.3, rel=1e-15)


def test_count_form_is_vectorised():
    b = np.array([[0.5, 0.3], [0.5, 0.5]])
    k = np.array([[1, 0], [2, 0]])
    lam = np.array([[2, 3], [2, 0]])
    out = bayes_counts(b, k, lam, pd=0.8, pf=0.1)
    expected = np.array([[0.64, 0.3 * 0.008 / (0.3 * 0.008 + 0.7 * 0.729)], [0.32 / 0.325, 0.5]])
    np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_counts_equal_reports_one_by_one():
    b, pd, pf = 0.37, 0.75, 0.2
    for lam in range(6):
        for k in range(lam + 1):
            seq = np.float64(b)
            for o in [1] * k + [0] * (lam - k):
                seq = bayes_update(seq, o, pd=pd, pf=pf)
            assert float(bayes_counts(b, k, lam, pd=pd, pf=pf)) == pytest.approx(float(seq), rel=1e-12)


def test_heterogeneous_reports_hand_computed():
    # b = 0.3; sensor A (0.9, 0.2) says 1, sensor B (0.6, 0.05) says 0.
    # L1 = 0.9 * 0.4 = 0.36, L0 = 0.2 * 0.95 = 0.19 -> 0.108 / (0.108 + 0.133).
    expected = 0.108 / 0.241
    ab = bayes_update(bayes_update(0.3, 1, pd=0.9, pf=0.2), 0, pd=0.6, pf=0.05)
    ba = bayes_update(bayes_update(0.3, 0, pd=0.6, pf=0.05), 1, pd=0.9, pf=0.2)
    assert float(ab) == pytest.approx(expected, rel=1e-12)
    assert float(ba) == pytest.approx(expected, rel=1e-12)
    assert float(posterior(0.3, 0.36, 0.19)) == pytest.approx(expected, rel=1e-12)


def test_fuse_report_updates_only_covered_cells():
    belief = np.full((3, 3), 0.5)
    out = fuse_report(belief, [(0, 0), (1, 1), (2, 2)], [1, 0, 0], pd=0.8, pf=0.1)
    expected = np.full((3, 3), 0.5)
    expected[0, 0] = 8 / 9
    expected[1, 1] = expected[2, 2] = 2 / 11
    np.testing.assert_allclose(out, expected, rtol=1e-12)
    assert np.all(belief == 0.5), "fuse_report must return a new grid"
    empty = fuse_report(belief, [], [], pd=0.8, pf=0.1)
    assert np.array_equal(empty, belief) and empty is not belief


def test_fusion_of_several_searchers_is_order_independent():
    # Two heterogeneous searchers overlapping on (1, 1) and (1, 2).
    belief = np.full((3, 4), 0.4)
    a = ([(0, 0), (0, 1), (1, 0), (1, 1), (1, 2)], [1, 0, 0, 1, 0], (0.9, 0.2))
    b = ([(1, 1), (1, 2), (2, 1), (2, 2)], [1, 1, 0, 0], (0.7, 0.05))
    ab = fuse_report(fuse_report(belief, a[0], a[1], pd=a[2][0], pf=a[2][1]), b[0], b[1], pd=b[2][0], pf=b[2][1])
    ba = fuse_report(fuse_report(belief, b[0], b[1], pd=b[2][0], pf=b[2][1]), a[0], a[1], pd=a[2][0], pf=a[2][1])
    np.testing.assert_allclose(ab, ba, rtol=1e-12)
    # (1, 1): A says 1, B says 1 -> L1 = 0.9 * 0.7, L0 = 0.2 * 0.05.
    assert ab[1, 1] == pytest.approx(0.4 * 0.63 / (0.4 * 0.63 + 0.6 * 0.01), rel=1e-12)
    # (1, 2): A says 0, B says 1 -> L1 = 0.1 * 0.7, L0 = 0.8 * 0.05.
    assert ab[1, 2] == pytest.approx(0.4 * 0.07 / (0.4 * 0.07 + 0.6 * 0.04), rel=1e-12)
    assert ab[2, 3] == 0.4


def test_certain_beliefs_and_impossible_outcomes():
    # b = 0 and b = 1 are fixed points of any possible report.
    for o in (0, 1):
        assert float(bayes_update(0.0, o, pd=0.8, pf=0.1)) == 0.0
        assert float(bayes_update(1.0, o, pd=0.8, pf=0.1)) == 1.0
    # p_f = 0: a positive proves the target is there; p_d = 1: a negative proves it is not.
    assert float(bayes_update(0.3, 1, pd=0.6, pf=0.0)) == 1.0
    assert float(bayes_update(0.3, 0, pd=1.0, pf=0.2)) == 0.0
    # An outcome of probability 0 under the belief (0/0) leaves the belief unchanged.
    assert float(bayes_update(0.0, 1, pd=0.6, pf=0.0)) == 0.0
    assert float(bayes_update(1.0, 0, pd=1.0, pf=0.2)) == 1.0
    assert float(bayes_counts(0.0, 1, 2, pd=0.6, pf=0.0)) == 0.0
    out = bayes_update(np.array([0.0, 0.5, 1.0]), 1, pd=1.0, pf=0.0)
    assert not np.any(np.isnan(out))
    np.testing.assert_array_equal(out, [0.0, 1.0, 1.0])

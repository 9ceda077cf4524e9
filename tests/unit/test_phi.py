"""Phi(lambda, b) (eq_Phi_def) against hand-computed values and an independent enumeration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from common.model.belief import entropy, outcome_likelihoods, phi, phi_homogeneous


def h(p: float) -> float:
    return 0.0 if p in (0.0, 1.0) else -p * math.log2(p) - (1 - p) * math.log2(1 - p)


def test_entropy_hand_values():
    assert float(entropy(0.5)) == 1.0
    assert float(entropy(0.25)) == pytest.approx(0.25 * 2 + 0.75 * math.log2(4 / 3), rel=1e-14)
    assert float(entropy(0.0)) == 0.0 and float(entropy(1.0)) == 0.0
    np.testing.assert_allclose(entropy(np.array([0.1, 0.9])), [h(0.1), h(0.1)], rtol=1e-14)


def test_entropy_of_certain_cells_is_positive_zero():
    # A -0.0 would be written into traces and CLI output as "-0.0" / "-0".
    for p in (0.0, 1.0):
        assert math.copysign(1.0, float(entropy(p))) == 1.0


def test_phi_lambda_zero_is_prior_entropy():
    b = np.array([0.0, 0.1, 0.5, 0.77, 1.0])
    np.testing.assert_allclose(phi(b, []), [h(x) for x in b], rtol=1e-14)
    np.testing.assert_allclose(phi_homogeneous(0, b, pd=0.8, pf=0.1), [h(x) for x in b], rtol=1e-14)


def test_phi_lambda_one_hand_computed():
    # b = 0.5, p_d = 0.8, p_f = 0.1: P(1) = 0.45 -> 8/9; P(0) = 0.55 -> 2/11.
    expected = 0.45 * h(8 / 9) + 0.55 * h(2 / 11)
    assert float(phi_homogeneous(1, 0.5, pd=0.8, pf=0.1)) == pytest.approx(expected, rel=1e-12)
    # b = 0.2, p_d = 0.9, p_f = 0.3: P(1) = 0.42 -> 3/7; P(0) = 0.58 -> 1/29.
    expected = 0.42 * h(3 / 7) + 0.58 * h(1 / 29)
    assert float(phi([0.2], [(0.9, 0.3)])[0]) == pytest.approx(expected, rel=1e-12)


def test_phi_lambda_two_hand_computed():
    # b = 0.5, p_d = 0.8, p_f = 0.1, k positives of 2:
    # k=0: P_D = 0.04, P_F = 0.81, P_PD = 0.425, b~ = 0.02 / 0.425
    # k=1: P_D = 0.32, P_F = 0.18, P_PD = 0.25,  b~ = 0.16 / 0.25
    # k=2: P_D = 0.64, P_F = 0.01, P_PD = 0.325, b~ = 0.32 / 0.325
    expected = 0.425 * h(0.02 / 0.425) + 0.25 * h(0.64) + 0.325 * h(0.32 / 0.325)
    assert float(phi_homogeneous(2, 0.5, pd=0.8, pf=0.1)) == pytest.approx(expected, rel=1e-12)


def test_phi_heterogeneous_hand_computed():
    # b = 0.3, sensors A = (0.9, 0.2), B = (0.6, 0.05): four joint outcomes.
    b = 0.3
    total = 0.0
    for oa, ob in itertools.product((0, 1), repeat=2):
        l1 = (0.9 if oa else 0.1) * (0.6 if ob else 0.4)
        l0 = (0.2 if oa else 0.8) * (0.05 if ob else 0.95)
        p = b * l1 + (1 - b) * l0
        total += p * h(b * l1 / p)
    assert float(phi([b], [(0.9, 0.2), (0.6, 0.05)])[0]) == pytest.approx(total, rel=1e-12)
    assert float(phi([b], [(0.6, 0.05), (0.9, 0.2)])[0]) == pytest.approx(total, rel=1e-12)


def enumerate_phi(b: float, sensors) -> float:
    """Independent reference: sum over all 2^lambda report vectors, no binomial merging."""
    total = 0.0
    for bits in itertools.product((0, 1), repeat=len(sensors)):
        l1 = math.prod(pd if o else 1 - pd for (pd, _), o in zip(sensors, bits))
        l0 = math.prod(pf if o else 1 - pf for (_, pf), o in zip(sensors, bits))
        p = b * l1 + (1 - b) * l0
        if p > 0:
            total += p * h(b * l1 / p)
    return total


@pytest.mark.parametrize("lam", [1, 2, 3, 5])
@pytest.mark.parametrize("sensor", [(0.8, 0.1), (0.6, 0.3), (1.0, 0.0), (0.95, 0.0), (1.0, 0.2)])
def test_binomial_form_equals_enumeration_of_equal_sensors(lam, sensor):
    pd, pf = sensor
    b = np.array([0.0, 0.05, 0.3, 0.5, 0.9, 1.0])
    hom = phi_homogeneous(lam, b, pd=pd, pf=pf)
    het = phi(b, [sensor] * lam)
    ref = [enumerate_phi(float(x), [sensor] * lam) for x in b]
    np.testing.assert_allclose(hom, ref, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(het, ref, rtol=1e-10, atol=1e-13)


def test_outcome_likelihoods_are_distributions():
    for sensors in ([], [(0.8, 0.1)] * 3, [(0.9, 0.2), (0.6, 0.05), (0.9, 0.2)]):
        l1, l0 = outcome_likelihoods(sensors)
        assert l1.sum() == pytest.approx(1.0, rel=1e-14) and l0.sum() == pytest.approx(1.0, rel=1e-14)
    l1, l0 = outcome_likelihoods([(0.8, 0.1)] * 3)
    assert len(l1) == 4, "identical sensors merge into lambda + 1 binomial outcomes"

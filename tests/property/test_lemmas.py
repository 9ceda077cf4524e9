"""The paper's lemmas as properties: Lemma gain, Lemma target, Lemma KL."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from common.model.belief import entropy, kl_bernoulli, phi, total_entropy, transition
from common.model.strategies import strategy_family


@st.composite
def sensor(draw):
    pf = draw(st.one_of(st.just(0.0), st.floats(0.0, 0.99)))
    pd = draw(st.one_of(st.just(1.0), st.floats(pf, 1.0, exclude_min=True)))
    assume(pf < pd)
    return pd, pf


def mutual_information(b: float, sensors) -> float:
    """Independent reference for ``I(X; O)`` in bits, by enumerating every report vector."""
    import itertools

    total = 0.0
    for bits in itertools.product((0, 1), repeat=len(sensors)):
        l1 = math.prod(pd if o else 1 - pd for (pd, _), o in zip(sensors, bits))
        l0 = math.prod(pf if o else 1 - pf for (_, pf), o in zip(sensors, bits))
        p = b * l1 + (1 - b) * l0
        for px, lx in ((b, l1), (1 - b, l0)):
            if px * lx > 0:
                total += px * lx * math.log2(lx / p)
    return total


# ---------------------------------------------------------------- Lemma gain

@given(b=st.floats(0.0, 1.0, exclude_min=True, exclude_max=True), sensors=st.lists(sensor(), min_size=1, max_size=4))
@example(b=0.9999999999999999, sensors=[(0.375, 0.0)])  # Phi 7.4e-15 against h(b) 6.0e-15: rounding only
def test_lemma_gain_expected_posterior_entropy_is_below_prior_entropy(b, sensors):
    """``Phi(sensors, b) < h(b)`` for 0 < b < 1 and 0 <= p_f < p_d <= 1.

    The gap is the mutual information ``I(X; O) = h(b) - Phi``, which is
    positive but can be far below the rounding error of ``h(b)`` (about 1e-16
    h) when b is within ~1e-10 of 0 or 1, or p_d is barely above p_f: there both
    sides are equal as floats. So: the gap always equals an independently
    enumerated ``I(X; O)`` to rounding, never goes negative beyond rounding, and
    the inequality is asserted strictly wherever ``I(X; O)`` exceeds the rounding
    error of the two sides (1e-12 bits).
    """
    prior = float(entropy(b))
    expected = float(phi(np.array([b]), sensors)[0])
    info = mutual_information(b, sensors)
    assert abs((prior - expected) - info) <= 1e-12 + 1e-9 * info
    assert expected <= prior + 1e-12  # the rounding bound above: near b = 1, 1 - b~ has one ulp of 1 (1e-16) in it
    if info > 1e-12:
        assert expected < prior


@given(b=st.floats(0.0, 1.0), s=sensor(), lam=st.integers(0, 6))
def test_more_reports_never_raise_expected_entropy(b, s, lam):
    """Information never hurts on average: ``Phi(lambda + 1, b) <= Phi(lambda, b)``."""
    fewer = float(phi(np.array([b]), [s] * lam)[0])
    more = float(phi(np.array([b]), [s] * (lam + 1))[0])
    assert more <= fewer + 1e-12


# ---------------------------------------------------------------- Lemma target

@st.composite
def interior_belief(draw, *, radius: int):
    """A belief on a random grid whose support is at least ``radius`` cells away from the border.

    Lemma target needs this: at such cells every move of ``pi`` is feasible, so
    ``pi~ = pi`` there and the prediction is a convex combination of beliefs.
    """
    rows = draw(st.integers(2 * radius + 1, 2 * radius + 5))
    cols = draw(st.integers(2 * radius + 1, 2 * radius + 5))
    inner = (rows - 2 * radius) * (cols - 2 * radius)
    values = draw(st.lists(st.floats(0.0, 1.0), min_size=inner, max_size=inner))
    belief = np.zeros((rows, cols))
    belief[radius : rows - radius, radius : cols - radius] = np.reshape(values, (rows - 2 * radius, cols - 2 * radius))
    return belief


@st.composite
def any_strategy(draw, *, radius: int):
    """A member of the strategy family, or any distribution over the displacement square."""
    if draw(st.booleans()):
        names, pis = strategy_family(radius)
        return pis[draw(st.integers(0, len(names) - 1))]
    size = 2 * radius + 1
    w = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=size * size, max_size=size * size)))
    assume(w.sum() > 1e-3)
    return (w / w.sum()).reshape(size, size)


@given(data=st.data(), radius=st.integers(1, 2))
def test_lemma_target_on_beliefs_away_from_the_border(data, radius):
    """Prediction keeps the belief sum and does not lower total entropy (Lemma target).

    Only for beliefs zero within ``r_mt`` of the border: see
    ``test_lemma_target_fails_at_the_border`` for the counterexample there.
    """
    belief = data.draw(interior_belief(radius=radius))
    pi = data.draw(any_strategy(radius=radius))
    predicted = transition(belief, pi)
    assert np.all((predicted >= 0) & (predicted <= 1))
    assert math.isclose(predicted.sum(), belief.sum(), rel_tol=1e-12, abs_tol=1e-12)
    assert total_entropy(predicted) >= total_entropy(belief) - 1e-9


# ---------------------------------------------------------------- Lemma KL

@st.composite
def any_belief(draw):
    rows, cols = draw(st.integers(1, 6)), draw(st.integers(1, 6))
    values = draw(st.lists(st.floats(0.0, 1.0), min_size=rows * cols, max_size=rows * cols))
    return np.reshape(values, (rows, cols))


def kl_identity_gap(belief: np.ndarray) -> float:
    mean = float(belief.mean())
    lhs = float(kl_bernoulli(belief, mean).sum())
    rhs = belief.size * float(entropy(mean)) - total_entropy(belief)
    return abs(lhs - rhs)


# kl_bernoulli evaluates both branches of np.where; for a mean near the smallest
# float, 1 / mean overflows in the branch discarded for zero cells (harmless).
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@given(belief=any_belief())
def test_lemma_kl_identity(belief):
    """``sum_a KL(b_a || mean b) = |A| h(mean b) - sum_a h(b_a)`` (Lemma KL), to 1e-9."""
    mean = float(belief.mean())
    assume(0.0 < mean < 1.0)
    assert kl_identity_gap(belief) <= 1e-9


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@given(belief=any_belief(), data=st.data())
def test_lemma_kl_identity_on_predictions(belief, data):
    """The same identity for ``T(b, pi)``; its mean is that of ``b`` whenever no cell hits the cap."""
    names, pis = strategy_family(1)
    predicted = transition(belief, pis[data.draw(st.integers(0, len(names) - 1))])
    assume(0.0 < float(predicted.mean()) < 1.0)
    assert kl_identity_gap(predicted) <= 1e-9
    if predicted.max() < 1.0:
        assert math.isclose(predicted.mean(), belief.mean(), rel_tol=1e-12, abs_tol=1e-14)

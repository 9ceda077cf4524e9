"""The speed-ups outside the lookahead give the very same numbers as the code they replaced.

``transition`` on one grid runs a compiled loop; on a stack of grids the numpy
loop (the original algorithm). ``entropy``/``kl_bernoulli`` lost redundant
guards, ``TargetValue.scores`` interpolates all strategies in one go. All must
be bit-for-bit equal to the plain forms.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.model.belief import entropy, kl_bernoulli, transition
from common.model.strategies import strategy_family
from common.model.target_learning import _interp_rows


def _beliefs(rng: np.random.Generator, n: int):
    for _ in range(n):
        shape = tuple(int(x) for x in rng.integers(1, 14, 2))
        b = rng.random(shape) ** rng.choice([1, 5])
        b[rng.random(shape) < 0.1] = 0.0
        b[rng.random(shape) < 0.05] = 1.0
        yield b


def _pis(rng: np.random.Generator):
    _, family = strategy_family(1)
    _, family2 = strategy_family(2)
    corner = np.zeros((3, 3))
    corner[2, 2] = 1.0  # Z = 0 on the last row and column: those cells keep their weight
    sparse = rng.random((3, 3)) * (rng.random((3, 3)) < 0.5)
    return [family, family[int(rng.integers(len(family)))], family2, corner, sparse]


@pytest.mark.parametrize("seed", range(4))
def test_compiled_transition_equals_the_numpy_loop(seed):
    rng = np.random.default_rng(seed)
    for b in _beliefs(rng, 40):
        for pi in _pis(rng):
            compiled = transition(b, pi)
            numpy_loop = transition(b[None], pi)  # a stack of one grid takes the numpy path
            numpy_loop = numpy_loop[:, 0] if np.asarray(pi).ndim == 3 else numpy_loop[0]
            assert compiled.shape == numpy_loop.shape
            assert np.array_equal(compiled, numpy_loop)


def _entropy_guarded(p):
    q = 1.0 - p
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(p > 0.0, p * np.log2(np.where(p > 0.0, p, 1.0)), 0.0)
        b = np.where(q > 0.0, q * np.log2(np.where(q > 0.0, q, 1.0)), 0.0)
    return -(a + b)


def _kl_guarded(p, q):
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(p > 0.0, p * np.log2(np.where(p > 0.0, p, 1.0) / q), 0.0)
        b = np.where(p < 1.0, (1 - p) * np.log2(np.where(p < 1.0, 1 - p, 1.0) / (1 - q)), 0.0)
    return a + b


def test_entropy_and_kl_equal_the_guarded_forms():
    rng = np.random.default_rng(1)
    p = np.concatenate([rng.random(20_000), rng.random(2_000) ** 40, [0.0, 1.0, 5e-324, 1 - 1e-16, 0.5]])
    assert np.array_equal(entropy(p), _entropy_guarded(p))
    for q in (0.5, 1e-3, 0.999, 0.0123):
        assert np.array_equal(kl_bernoulli(p, q), _kl_guarded(p, q))


def test_interp_rows_equals_np_interp_column_by_column():
    rng = np.random.default_rng(2)
    xp = np.linspace(0.0, 1.0, 101)
    table = rng.random((101, 21))
    for x in [*rng.random(2_000), 0.0, 1.0, xp[37], xp[1], -0.5, 1.5]:
        expected = np.array([np.interp(float(x), xp, table[:, k]) for k in range(21)])
        assert np.array_equal(_interp_rows(float(x), xp, table), expected)

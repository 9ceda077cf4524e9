"""``TargetValue.scores`` in one compiled call (``kernels.score_kernel``) gives the very bits of its numpy
form (``_scores_numpy``: ``np.mean``, ``transition``, ``kl_sum``, ``_interp_rows``, ``np.interp``), and the
pieces it reproduces (numpy's pairwise mean, ``np.interp``) are bit-identical to numpy on many inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.kernels.numpy_exact import mean_kernel, np_interp
from common.model.belief import move_normaliser, transition
from common.model.strategies import strategy_family
from common.model.target_learning import TargetValue


def _bits(x) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_mean_kernel_is_np_mean_bit_for_bit():
    rng = np.random.default_rng(0)
    shapes = [(r, c) for r in (1, 2, 3, 7, 8, 9, 10, 11, 16, 17) for c in (1, 5, 8, 10, 13)]
    shapes += [(12, 12), (32, 32), (33, 31), (64, 64), (90, 91), (128, 128), (140, 139), (1, 129), (1, 1000)]
    for shape in shapes:
        for scale in (1, 3, 40):
            b = rng.random(shape) ** scale
            assert _bits(mean_kernel(b)) == _bits(np.mean(b)), shape
        wide = rng.random(shape) * 10.0 ** rng.integers(-300, 300, shape)  # rounding everywhere
        assert _bits(mean_kernel(wide)) == _bits(np.mean(wide)), shape
    for b in (np.full((3, 3), -0.0), np.full((10, 10), -0.0), np.zeros((10, 10)), np.ones((10, 10)),
              np.full((20, 20), 1e-320), np.array([[1e308, 1e308, -1e308] * 50])):
        assert _bits(mean_kernel(b)) == _bits(np.mean(b))
    for _ in range(3000):
        b = rng.random(tuple(int(x) for x in rng.integers(1, 40, 2))) ** rng.choice([1, 5])
        assert _bits(mean_kernel(b)) == _bits(np.mean(b))


def test_np_interp_reproduction_is_np_interp_bit_for_bit():
    rng = np.random.default_rng(1)
    grids = [np.linspace(0.0, 1.0, 101), np.linspace(0.0, 1.0, 2), np.linspace(0.0, 1.0, 3),
             np.linspace(0.0, 1.0, 11), np.sort(rng.random(50)), np.cumsum(rng.random(7) + 1e-3) - 2.0]
    for xp in grids:
        tables = [rng.random(xp.size), rng.normal(size=xp.size) * 1e3, np.zeros(xp.size)]
        spiky = rng.random(xp.size)
        spiky[rng.integers(xp.size)] = np.inf
        spiky[rng.integers(xp.size)] = -np.inf
        tables.append(spiky)  # nan slopes: the fall-backs of np.interp
        xs = np.concatenate([rng.random(500) * 1.4 - 0.2, xp, np.nextafter(xp, np.inf), np.nextafter(xp, -np.inf),
                             [np.nan, np.inf, -np.inf, -0.0, 0.0, xp[0] - 1.0, xp[-1] + 1.0]])
        for fp in tables:
            for x in xs:
                expected = np.interp(float(x), xp, fp)
                got = np_interp(float(x), xp, fp)
                assert _bits(got) == _bits(expected) or (np.isnan(got) and np.isnan(expected)), (x, xp.size)


def _value(rng: np.random.Generator, mobility: int, n_points: int = 101, xi: float = 0.5) -> TargetValue:
    names, pis = strategy_family(mobility)
    k = len(names)
    grid = np.linspace(0.0, 1.0, n_points)
    return TargetValue(
        grid=grid, value=rng.normal(size=n_points) * 10.0,
        next_mean=np.clip(grid[:, None] + rng.normal(size=(n_points, k)) * 0.05, 0.0, 1.0),
        reward=np.zeros((n_points, k)), samples=np.ones((n_points, k), dtype=np.int64), names=names,
        pis=np.array(pis), xi=xi, iterations=1, config_hash="test",
    )


def _beliefs(rng: np.random.Generator, shape, n: int):
    for t in range(n):
        b = rng.random(shape) ** rng.choice([1, 3, 10, 40])
        if t % 5 == 0:
            b[rng.random(shape) < 0.3] = 0.0
        if t % 7 == 0:
            b[rng.random(shape) < 0.3] = 1.0
        if t % 11 == 0:
            b[:] = rng.choice([0.0, 1.0, 0.5, 1e-300, -0.0])
        if t % 13 == 0:
            b[rng.random(shape) < 0.2] = -0.0
        yield b


@pytest.mark.parametrize("mobility,shape", [(1, (10, 10)), (1, (1, 1)), (1, (3, 7)), (2, (6, 5)), (1, (13, 12))])
def test_scores_kernel_is_the_numpy_form(mobility, shape):
    rng = np.random.default_rng(mobility * 100 + shape[0])
    value = _value(rng, mobility)
    for b in _beliefs(rng, shape, 400):
        fast = value.scores(b)
        assert value._score_args[shape], "the compiled form applies"
        assert _bits(fast) == _bits(value._scores_numpy(b))
        assert value.choose(b) == int(np.argmax(value._scores_numpy(b)))


def test_scores_kernel_where_a_normaliser_is_zero_and_at_the_table_ends():
    rng = np.random.default_rng(7)
    value = _value(rng, 1, n_points=11, xi=0.9)
    corner = np.zeros((3, 3))
    corner[2, 2] = 1.0  # Z = 0 on the last row and column: those cells keep their weight (the plain loop)
    sparse = rng.random((3, 3)) * (rng.random((3, 3)) < 0.5)
    pis = np.concatenate([value.pis, corner[None], sparse[None]])
    k = pis.shape[0]
    value = TargetValue(
        grid=value.grid, value=value.value, next_mean=np.concatenate([value.next_mean, rng.random((11, 2))], axis=1),
        reward=np.zeros((11, k)), samples=np.ones((11, k), dtype=np.int64), names=(*value.names, "corner", "sparse"),
        pis=pis, xi=value.xi, iterations=1, config_hash="test",
    )
    assert move_normaliser(corner, (8, 8)).min() == 0.0
    for b in _beliefs(rng, (8, 8), 300):
        assert _bits(value.scores(b)) == _bits(value._scores_numpy(b))
    # the mean on a knot of the value grid, and at both ends
    for level in (*value.grid, 0.0, 1.0):
        b = np.full((8, 8), level)
        assert _bits(value.scores(b)) == _bits(value._scores_numpy(b))


def test_scores_of_other_arrays_take_the_numpy_form_with_the_same_values():
    rng = np.random.default_rng(8)
    value = _value(rng, 1)
    b = rng.random((10, 10))
    expected = value._scores_numpy(b)
    readonly = b.copy()
    readonly.flags.writeable = False
    for other in (readonly, np.asfortranarray(b), b.tolist()):
        assert _bits(value.scores(other)) == _bits(expected)
    strided = np.repeat(b, 2, axis=1)[:, ::2]
    assert _bits(value.scores(strided)) == _bits(value._scores_numpy(strided))
    unsorted = dataclasses.replace(value, grid=value.grid[::-1].copy())
    unsorted.scores(b)
    assert unsorted._score_args[(10, 10)] == ()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_transition_with_non_finite_weights_or_negative_zeros_is_the_numpy_loop():
    rng = np.random.default_rng(9)
    weird = rng.random((3, 3))
    weird[0, 1] = np.inf
    nan = rng.random((3, 3))
    nan[1, 1] = np.nan
    _, family = strategy_family(1)
    for b in _beliefs(rng, (6, 7), 60):
        for pi in (weird, nan, np.array(family)):
            compiled = transition(b, pi)
            numpy_loop = transition(b[None], pi)
            numpy_loop = numpy_loop[:, 0] if pi.ndim == 3 else numpy_loop[0]
            assert compiled.tobytes() == numpy_loop.tobytes() or np.array_equal(compiled, numpy_loop, equal_nan=True)

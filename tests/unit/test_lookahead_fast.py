"""The optimised lookahead (common.model.policies) against the plain reference (tests/reference_lookahead.py).

Random beliefs (with exact 0s and 1s), positions in corners, on edges and inside,
neighbour configurations from none to stacked and overlapping, homogeneous and
two-type teams, r_s in {0, 1, 2}, mobilities 1 and 2, random and family
strategies (some with zero weights), both expectation branches. Values must agree
to 1e-9 relative (or 1e-12 bits), the branch flag exactly, the number of random draws exactly
(the generator's state afterwards), and the decision (best_move).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from common.kernels.logarithm import log2_many
from common.model.geometry import feasible_moves
from common.model.policies import TIE_TOLERANCE, SearchGeometry, Team, best_move, immediate_values, lookahead_values
from common.model.strategies import strategy_family

_spec = importlib.util.spec_from_file_location("reference_lookahead", Path(__file__).parents[1] / "reference_lookahead.py")
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)

RTOL = 1e-9
# Values are sums of entropies in bits; where a window holds almost no entropy (1e-11 bits) the
# reference's own rounding (2e-16 absolute) is above 1e-9 relative, so differences up to
# 1e-12 bits count as equal too.
ATOL = 1e-12
N_CASES = 240
SENSOR_TYPES = ((0.8, 0.1), (0.6, 0.05), (0.95, 0.3), (1.0, 0.0), (0.7, 0.0), (1.0, 0.2))


def _position(rng: np.random.Generator, shape: tuple[int, int]) -> tuple[int, int]:
    rows, cols = shape
    kind = rng.integers(3)
    if kind == 0:  # a corner
        return (int(rng.choice([0, rows - 1])), int(rng.choice([0, cols - 1])))
    if kind == 1:  # an edge
        if rng.random() < 0.5:
            return (int(rng.choice([0, rows - 1])), int(rng.integers(cols)))
        return (int(rng.integers(rows)), int(rng.choice([0, cols - 1])))
    return (int(rng.integers(rows)), int(rng.integers(cols)))


def _belief(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    kind = rng.integers(4)
    if kind == 0:
        b = rng.random(shape)
    elif kind == 1:  # mostly small, like a belief late in a run
        b = rng.random(shape) ** 6
    elif kind == 2:  # near-flat
        b = 0.5 + 0.01 * rng.standard_normal(shape)
    else:  # extremes
        b = rng.choice([1e-12, 1e-3, 0.3, 0.999, 1.0 - 1e-12], size=shape)
    mask = rng.random(shape)
    b = np.where(mask < 0.05, 0.0, np.where(mask > 0.97, 1.0, b))
    return np.clip(b, 0.0, 1.0)


def _pi(rng: np.random.Generator, mobility: int) -> np.ndarray:
    names, pis = strategy_family(mobility)
    if rng.random() < 0.6:
        return np.array(pis[int(rng.integers(len(names)))])
    size = 2 * mobility + 1
    pi = rng.random((size, size)) * (rng.random((size, size)) < 0.7)
    if pi.sum() == 0.0:
        pi[mobility, mobility] = 1.0
    return pi / pi.sum()


def _case(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    rs = int(rng.choice([0, 1, 1, 2]))
    rm = int(rng.choice([1, 1, 2]))
    rt = int(rng.choice([1, 1, 2]))
    rows = int(rng.integers(1, 14)) if rng.random() < 0.15 else int(rng.integers(4, 14))
    cols = int(rng.integers(1, 14)) if rng.random() < 0.15 else int(rng.integers(4, 14))
    shape = (rows, cols)
    heterogeneous = rng.random() < 0.5
    n_others = int(rng.choice([0, 0, 1, 2, 3, 5]))
    chosen = rng.choice(len(SENSOR_TYPES), size=2, replace=False)
    kinds = [SENSOR_TYPES[int(chosen[0])]] + [
        SENSOR_TYPES[int(chosen[int(rng.integers(2))])] if heterogeneous else SENSOR_TYPES[int(chosen[0])]
        for _ in range(n_others)
    ]
    team = Team.from_sensors(dict(enumerate(kinds)))
    position = _position(rng, shape)
    others = []
    for j in range(1, n_others + 1):
        mode = rng.integers(4)
        if mode == 0:  # on top of this searcher
            pos = position
        elif mode == 1:  # nearby: overlapping coverage or region
            pos = (
                int(np.clip(position[0] + rng.integers(-rs - 2 * rm - 1, rs + 2 * rm + 2), 0, rows - 1)),
                int(np.clip(position[1] + rng.integers(-rs - 2 * rm - 1, rs + 2 * rm + 2), 0, cols - 1)),
            )
        elif mode == 2 and others:  # stacked on another neighbour
            pos = others[int(rng.integers(len(others)))][0]
        else:
            pos = _position(rng, shape)
        others.append((pos, team.type_index(j)))
    exact = rng.random() < 0.5
    return dict(
        prior=_belief(rng, shape), pi=_pi(rng, rt), position=position, own_type=team.type_index(0),
        others=others, team=team, geo=SearchGeometry(shape, rs, rm, rt),
        xi=float(rng.choice([0.5, 0.9, 0.25])),
        max_outcomes=int(rng.choice([512, 4096])) if exact else int(rng.choice([1, 16, 200])),
        mc_samples=int(rng.choice([1, 7, 64, 200])),
        rng_seed=int(rng.integers(1 << 31)),
    )


def _call(fn, case: dict):
    args = {k: v for k, v in case.items() if k != "rng_seed"}
    rng = np.random.default_rng(case["rng_seed"])
    values, used_mc = fn(**args, rng=rng)
    return np.asarray(values), used_mc, rng.bit_generator.state


_REFERENCE: dict[int, tuple] = {}


def _reference(seed: int) -> tuple:
    """The reference's answer for case ``seed`` (computed once per test session)."""
    if seed not in _REFERENCE:
        _REFERENCE[seed] = _call(ref.lookahead_values, _case(seed))
    return _REFERENCE[seed]


def _assert_same_decision(fast: np.ndarray, slow: np.ndarray) -> None:
    """The decision rule of the searchers (best_move: ties to the first move) picks the same move."""
    assert best_move(fast) == best_move(slow)


@pytest.mark.parametrize("seed", range(N_CASES))
def test_lookahead_matches_reference(seed):
    case = _case(seed)
    fast, fast_mc, fast_state = _call(lookahead_values, case)
    slow, slow_mc, slow_state = _reference(seed)
    n_moves = len(feasible_moves(case["position"], case["geo"].searcher_mobility, case["geo"].shape))
    assert fast.shape == slow.shape == (n_moves,)
    np.testing.assert_allclose(fast, slow, rtol=RTOL, atol=ATOL)
    assert fast_mc == slow_mc
    assert fast_state == slow_state  # same number and kind of draws
    _assert_same_decision(fast, slow)


@pytest.mark.parametrize("seed", range(N_CASES))
def test_immediate_matches_reference(seed):
    case = _case(seed)
    args = {k: case[k] for k in ("prior", "position", "own_type", "others", "team", "geo")}
    fast = immediate_values(**args)
    slow = ref.immediate_values(**args)
    np.testing.assert_allclose(fast, slow, rtol=RTOL, atol=ATOL)
    _assert_same_decision(np.asarray(fast), np.asarray(slow))


def test_both_branches_are_exercised():
    """The random cases above really cover exact and Monte Carlo, and heterogeneous teams."""
    flags = set()
    kinds = set()
    for seed in range(N_CASES):
        case = _case(seed)
        flags.add(_reference(seed)[1])
        kinds.add(len(case["team"].types))
    assert {True, False} <= flags
    assert kinds == {1, 2}


@pytest.mark.parametrize("seed", range(40))
def test_xi_zero_is_immediate_values(seed):
    case = dict(_case(seed), xi=0.0)
    values, used_mc, state = _call(lookahead_values, case)
    args = {k: case[k] for k in ("prior", "position", "own_type", "others", "team", "geo")}
    np.testing.assert_array_equal(values, immediate_values(**args))
    assert used_mc is False
    assert state == np.random.default_rng(case["rng_seed"]).bit_generator.state  # no draws


def test_same_seed_same_monte_carlo_values():
    case = _case(3)
    case.update(max_outcomes=1, mc_samples=100)
    first = _call(lookahead_values, case)
    second = _call(lookahead_values, case)
    assert first[1] is True
    np.testing.assert_array_equal(first[0], second[0])
    other = _call(lookahead_values, dict(case, rng_seed=case["rng_seed"] + 1))
    assert not np.array_equal(first[0], other[0])


def test_many_local_outcomes_match_reference():
    """Stacked neighbours of two types and r_mt = 2: cells with more local outcomes than a code holds."""
    team = Team.from_sensors({0: (0.8, 0.1), **{j: ((0.8, 0.1) if j % 2 else (0.6, 0.05)) for j in range(1, 9)}})
    geo = SearchGeometry((9, 9), 2, 1, 2)
    rng = np.random.default_rng(5)
    case = dict(
        prior=rng.random((9, 9)), pi=_pi(rng, 2), position=(4, 4), own_type=team.type_index(0),
        others=[((4 + (j % 2), 4), team.type_index(j)) for j in range(1, 9)], team=team, geo=geo,
        xi=0.5, max_outcomes=4096, mc_samples=16, rng_seed=11,
    )
    fast, fast_mc, fast_state = _call(lookahead_values, case)
    slow, slow_mc, slow_state = _call(ref.lookahead_values, case)
    assert fast_mc and slow_mc
    np.testing.assert_allclose(fast, slow, rtol=RTOL, atol=ATOL)
    assert fast_state == slow_state
    _assert_same_decision(fast, slow)


def test_best_move_breaks_rounding_level_ties_by_move_order():
    assert best_move(np.array([3.0, 1.0, 2.0])) == 1
    assert best_move(np.array([2.0, 1.0 + 1e-15, 1.0, 1.0])) == 1  # equal up to rounding: the first
    assert best_move(np.array([1.0 + 10 * TIE_TOLERANCE, 1.0])) == 1  # a real difference
    assert best_move(np.array([50.0, 40.0 + 1e-12, 40.0])) == 1


def test_vectorised_log2_is_within_two_ulp_of_numpy():
    rng = np.random.default_rng(0)
    x = np.concatenate([
        rng.random(50_000), rng.random(5_000) ** 60, 1.0 - rng.random(5_000) * 1e-9, 1.0 + rng.random(1000),
        [1.0, 0.5, 2.0, 0.7071067811865476, 1.4142135623730951, np.nextafter(1.0, 0.0), 2.2250738585072014e-308],
    ])
    out = np.empty_like(x)
    log2_many(x, out)
    expected = np.log2(x)
    ulps = np.abs(out - expected) / np.spacing(np.abs(expected))
    assert np.all(ulps[expected != 0.0] <= 2.0)
    assert out[x == 1.0][0] == 0.0
    edge = np.array([0.0, 5e-324, 1e-310])  # 0 log 0 = 0 needs a finite logarithm there
    out = np.empty(3)
    log2_many(edge, out)
    assert np.all(np.isfinite(out))


def test_vectorised_log2_at_the_fold_and_over_the_exponent_range():
    """The mantissa fold happens in the bits (no compare): the doubles around sqrt(2) and sqrt(1/2) at
    several exponents, and values over the whole normal range, stay within 3 ulp of numpy.log2 (as the
    series it replaced), exact at powers of 2."""
    rng = np.random.default_rng(1)
    around = np.frombuffer(np.arange(-3000, 3000, dtype=np.int64) + np.float64(np.sqrt(2.0)).view(np.int64), np.float64)
    x = np.concatenate([
        np.concatenate([around * 2.0 ** k for k in (-1000, -40, -1, 0, 1, 30, 1000)]),
        np.exp2(rng.uniform(-1021.0, 1023.0, 100_000)), 1.0 + rng.uniform(-1e-12, 1e-12, 10_000),
        2.0 ** np.arange(-1022.0, 1024.0),
    ])
    out = np.empty_like(x)
    log2_many(x, out)
    expected = np.log2(x)
    nonzero = expected != 0.0
    ulps = np.abs(out - expected)[nonzero] / np.spacing(np.abs(expected[nonzero]))
    assert np.all(ulps <= 3.0)
    assert np.array_equal(out[-2046:], np.arange(-1022.0, 1024.0))


def test_more_scenarios_than_narrow_codes_hold():
    """Above 2^15 scenarios the kernel keeps its outcome rows and codes in int32 (else uint16): a Monte
    Carlo mean over 40000 draws is the mean of the values over its two halves of 20000 (the same draws:
    one row-major array), and exact enumerations of 46656 joint outcomes match the reference."""
    team = Team.from_sensors({0: (0.8, 0.1), 1: (0.8, 0.1), 2: (0.8, 0.1)})
    geo = SearchGeometry((10, 10), 1, 1, 1)
    rng = np.random.default_rng(7)
    case = dict(
        prior=rng.random((10, 10)) * 0.4, pi=_pi(rng, 1), position=(4, 4), own_type=0,
        others=[((5, 5), 0), ((4, 3), 0)], team=team, geo=geo, xi=0.5, max_outcomes=1, mc_samples=40_000,
    )
    whole, used_mc = lookahead_values(**case, rng=np.random.default_rng(3))
    assert used_mc
    halves = np.random.default_rng(3)
    first, _ = lookahead_values(**dict(case, mc_samples=20_000), rng=halves)
    second, _ = lookahead_values(**dict(case, mc_samples=20_000), rng=halves)
    np.testing.assert_allclose(whole, (first + second) / 2, rtol=1e-12)
    # a neighbour on the same cell: a move to an edge neighbour has 3^6 2^6 = 46656 joint outcomes (exact)
    case = dict(case, team=Team.from_sensors({0: (0.8, 0.1), 1: (0.8, 0.1)}), others=[((4, 4), 0)],
                max_outcomes=50_000, mc_samples=16, rng_seed=5)
    fast, fast_mc, fast_state = _call(lookahead_values, case)
    slow, slow_mc, slow_state = _call(ref.lookahead_values, case)
    assert fast_mc and slow_mc  # the diagonal moves (82944 outcomes) are Monte Carlo
    np.testing.assert_allclose(fast, slow, rtol=RTOL, atol=ATOL)
    assert fast_state == slow_state

"""Reference lookahead: a frozen copy of the plain implementation (commit 96fc469), for tests only.

``immediate_values`` and ``lookahead_values`` below are the original, obviously
correct loops of :mod:`common.model.policies` (and the belief helpers they used,
copied from :mod:`common.model.belief`), kept verbatim so the optimised functions can
be compared with them (tests/unit/test_lookahead_fast.py). Do not optimise this
file. One change since the freeze, of the convention rather than the algorithm: the
Monte Carlo uniforms are drawn for the cells some candidate can cover only (a
neighbour covers them, or they lie within ``r_s + r_ms`` of the position), one
column each in row-major order, instead of for every cell of the region. ``team.table`` is replaced by the local
``_table`` so nothing here depends
on the optimised code except the small data classes and geometry helpers.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from functools import lru_cache
from math import comb

import numpy as np

from common.model.geometry import Position, feasible_moves, window
from common.model.policies import SearchGeometry, Team

CAP = 1.0
Sensor = tuple[float, float]

def entropy(p: np.ndarray | float) -> np.ndarray:
    """Binary entropy ``h(p) = -p log2 p - (1-p) log2 (1-p)``, with ``h(0) = h(1) = 0``."""
    p = np.asarray(p, dtype=np.float64)
    q = 1.0 - p
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(p > 0.0, p * np.log2(np.where(p > 0.0, p, 1.0)), 0.0)
        b = np.where(q > 0.0, q * np.log2(np.where(q > 0.0, q, 1.0)), 0.0)
    return -(a + b)


def posterior(b: np.ndarray | float, l1, l0) -> np.ndarray:
    """``b L1 / (b L1 + (1-b) L0)``: Bayes with likelihoods of the outcome given target / no target.

    Where the denominator is 0 (an impossible outcome) the prior is returned.
    """
    b = np.asarray(b, dtype=np.float64)
    num = b * l1
    den = num + (1.0 - b) * l0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), b)


def outcome_likelihoods(sensors: Sequence[Sensor]) -> tuple[np.ndarray, np.ndarray]:
    """Distinct joint outcomes of the reports of ``sensors`` on one cell.

    Returns ``(L1, L0)``: for every outcome, its probability if the target is in
    the cell and if it is not. Identical sensors are merged into binomial counts
    (Lemma homo_prob), so ``lambda`` homogeneous sensors give ``lambda + 1``
    outcomes; no sensors give the single empty outcome ``(1, 1)``.
    """
    l1 = np.ones(1)
    l0 = np.ones(1)
    for (pd, pf), n in sorted(Counter(sensors).items()):
        ks = np.arange(n + 1)
        binom = np.array([comb(n, int(k)) for k in ks], dtype=np.float64)
        g1 = binom * pd**ks * (1.0 - pd) ** (n - ks)
        g0 = binom * pf**ks * (1.0 - pf) ** (n - ks)
        l1 = np.outer(l1, g1).ravel()
        l0 = np.outer(l0, g0).ravel()
    return l1, l0


def move_normaliser_region(pi: np.ndarray, shape: tuple[int, int], rows: slice, cols: slice) -> np.ndarray:
    """:func:`move_normaliser` evaluated only on the cells ``[rows, cols]`` of the grid."""
    pi = np.asarray(pi, dtype=np.float64)
    radius = (pi.shape[-1] - 1) // 2
    r = np.arange(rows.start, rows.stop)
    c = np.arange(cols.start, cols.stop)
    offsets = np.arange(-radius, radius + 1)
    row_ok = ((r[None, :] + offsets[:, None]) >= 0) & ((r[None, :] + offsets[:, None]) < shape[0])
    col_ok = ((c[None, :] + offsets[:, None]) >= 0) & ((c[None, :] + offsets[:, None]) < shape[1])
    # Z[r, c] = sum_{i, j} pi[i, j] row_ok[i, r] col_ok[j, c]
    return np.einsum("...ij,ir,jc->...rc", pi, row_ok.astype(np.float64), col_ok.astype(np.float64))


def transition_window(
    post_region: np.ndarray,
    pi: np.ndarray,
    z_region: np.ndarray,
    *,
    offset: tuple[int, int],
    size: tuple[int, int],
) -> np.ndarray:
    """:func:`transition` evaluated on a target window only, from a region around it.

    ``post_region`` is ``(..., h, w)``: the posterior on a grid-clipped region that
    contains every cell within ``r_mt`` of the target window (cells outside the
    region are off the grid). ``z_region`` is :func:`move_normaliser_region` on that
    region. The target window starts at ``offset`` (row, col) inside the region and
    has ``size`` cells. Equal to slicing :func:`transition` of the whole grid.
    """
    radius = (pi.shape[-1] - 1) // 2
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(z_region > 0.0, post_region / np.where(z_region > 0.0, z_region, 1.0), 0.0)
    h, w = post_region.shape[-2:]
    padded = np.zeros(post_region.shape[:-2] + (h + 2 * radius, w + 2 * radius))
    padded[..., radius : radius + h, radius : radius + w] = q
    r0, c0 = offset
    th, tw = size
    stay = np.where(z_region > 0.0, 0.0, post_region)[..., r0 : r0 + th, c0 : c0 + tw]
    out = np.array(stay, copy=True)
    for i in range(pi.shape[-2]):
        for j in range(pi.shape[-1]):
            p = pi[i, j]
            if p == 0.0:
                continue
            dr, dc = i - radius, j - radius
            sr = r0 - dr + radius
            sc = c0 - dc + radius
            out += p * padded[..., sr : sr + th, sc : sc + tw]
    return np.minimum(out, CAP)


@lru_cache(maxsize=4096)
def _table(types: tuple[tuple[float, float], ...], key: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    sensors = [types[k] for k, n in enumerate(key) for _ in range(n)]
    return outcome_likelihoods(sensors)


def phi_cells(b: np.ndarray, counts: np.ndarray, team: Team) -> np.ndarray:
    """``Phi`` (``eq_Phi_def``) per cell: ``b`` is ``(..., n)``, ``counts`` ``(types, n)``."""
    b = np.asarray(b, dtype=np.float64)
    out = np.empty_like(b)
    if counts.shape[0] == 1:
        keys = np.unique(counts[0])
        groups = [((int(k),), counts[0] == k) for k in keys]
    else:
        uniq, inverse = np.unique(counts.T, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        groups = [(tuple(int(x) for x in key), inverse == g) for g, key in enumerate(uniq)]
    for key, idx in groups:
        cells = b[..., idx]
        if sum(key) == 0:
            out[..., idx] = entropy(cells)
            continue
        l1, l0 = _table(team.types, key)
        bb = cells[..., None]
        prob = bb * l1 + (1.0 - bb) * l0
        out[..., idx] = np.sum(prob * entropy(posterior(bb, l1, l0)), axis=-1)
    return out


def _others_counts(others: list[tuple[Position, int]], team: Team, geo: SearchGeometry) -> np.ndarray:
    counts = np.zeros((len(team.types),) + geo.shape, dtype=np.int64)
    for pos, kind in others:
        counts[(kind,) + window(pos, geo.sensing_radius, geo.shape)] += 1
    return counts


def _shift(cells: tuple[slice, slice], row0: int, col0: int) -> tuple[slice, slice]:
    rows, cols = cells
    return slice(rows.start - row0, rows.stop - row0), slice(cols.start - col0, cols.stop - col0)


def _box_sums(delta: np.ndarray, origin: tuple[int, int], moves, radius: int, shape) -> np.ndarray:
    """Sum of ``delta[..., window]`` over the coverage square of each move (window at ``origin``)."""
    sums = []
    for move in moves:
        rows, cols = window(move, radius, shape)
        sums.append(
            delta[..., rows.start - origin[0] : rows.stop - origin[0], cols.start - origin[1] : cols.stop - origin[1]].sum(
                axis=(-2, -1)
            )
        )
    return np.stack(sums, axis=-1)


def immediate_values(
    *,
    prior: np.ndarray,
    position: Position,
    own_type: int,
    others: list[tuple[Position, int]],
    team: Team,
    geo: SearchGeometry,
    others_counts: np.ndarray | None = None,
) -> np.ndarray:
    """First term of ``eq_lookahead_cost`` for every feasible move ``p`` (fixed move order).

    ``sum_{a in W(v)} Phi(lambda(a), b_a)`` over the window ``W(v)`` of radius
    ``r_s + r_ms`` around the current position ``v``, where ``lambda`` counts the
    new coverage ``C(p)`` and the neighbours' last coverage. This is the utility
    ``u_i`` and, alone, the weak searcher's value.
    """
    if others_counts is None:
        others_counts = _others_counts(others, team, geo)
    rs, rm = geo.sensing_radius, geo.searcher_mobility
    rows, cols = window(position, rs + rm, geo.shape)
    b = prior[rows, cols]
    oc = others_counts[:, rows, cols].reshape(len(team.types), -1)
    g0 = phi_cells(b.ravel(), oc, team)
    oc1 = oc.copy()
    oc1[own_type] += 1
    g1 = phi_cells(b.ravel(), oc1, team)
    delta = (g1 - g0).reshape(b.shape)
    moves = feasible_moves(position, rm, geo.shape)
    return g0.sum() + _box_sums(delta, (rows.start, cols.start), moves, rs, geo.shape)


def lookahead_values(
    *,
    prior: np.ndarray,
    pi: np.ndarray,
    position: Position,
    own_type: int,
    others: list[tuple[Position, int]],
    team: Team,
    geo: SearchGeometry,
    xi: float,
    max_outcomes: int,
    mc_samples: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, bool]:
    """``eq_lookahead_cost`` for every feasible move (fixed move order); smaller is better.

    ``value(p) = sum_{a in W(v)} Phi(lambda(a), b_a)
    + xi E_o[ min_{p'} sum_{a in U(v)} Phi(lambda'(a), b'_a(o)) ]`` where ``W(v)`` is
    the window of radius ``r_s + r_ms`` around the current position ``v``,
    ``U(v)`` the window of radius ``r_s + 2 r_ms`` around ``v`` (the smallest one
    holding every next-step coverage ``C(p')``), ``o`` the joint outcome on the
    covered cells within ``r_mt`` of ``U(v)`` (the cells that matter),
    ``b'(o) = T(b~(o), pi)``, and ``lambda'`` uses ``p'`` for this searcher and
    the neighbours' last positions for the others.

    Choices beyond the paper, written down:
    - The paper writes ``max`` for the inner optimum; searchers *minimise*
      entropy, so it is a ``min`` here.
    - The second sum runs over one window shared by all candidates. Summing
      over the window around each candidate ``p`` (the first reading, docs/modelling.md)
      rewards candidates whose window the grid clips, since clipped cells add no
      entropy: in the E1 scenario all three searchers then parked in corners.
    - The expectation is exact while the number of joint outcomes is at most
      ``max_outcomes``, else a Monte Carlo mean over ``mc_samples`` draws from
      ``rng``; the draws are common to all candidates (common random numbers),
      so candidates are compared on the same samples.

    Returns ``(values, used_monte_carlo)``.
    """
    oc_full = _others_counts(others, team, geo)
    first = immediate_values(
        prior=prior, position=position, own_type=own_type, others=others, team=team, geo=geo,
        others_counts=oc_full,
    )
    if xi == 0.0:
        return first, False
    rs, rm, rt = geo.sensing_radius, geo.searcher_mobility, geo.target_mobility
    n_types = len(team.types)
    moves = feasible_moves(position, rm, geo.shape)
    second = np.empty(len(moves))
    used_mc = False
    rrows, rcols = window(position, rs + 2 * rm + rt, geo.shape)  # the cells that matter
    urows, ucols = window(position, rs + 2 * rm, geo.shape)  # U(v)
    region_prior = prior[rrows, rcols]
    z = move_normaliser_region(pi, geo.shape, rrows, rcols)
    oc = oc_full[:, urows, ucols].reshape(n_types, -1)
    oc1 = oc.copy()
    oc1[own_type] += 1
    uniforms = None  # common random numbers for Monte Carlo, drawn once per decision
    for m, p in enumerate(moves):
        counts = oc_full[:, rrows, rcols].copy()
        counts[(own_type,) + _shift(window(p, rs, geo.shape), rrows.start, rcols.start)] += 1
        covered = np.argwhere(counts.sum(axis=0) > 0)  # row-major
        probs, posts = [], []
        for r, c in covered:
            l1, l0 = _table(team.types, tuple(int(x) for x in counts[:, r, c]))
            b = region_prior[r, c]
            probs.append(b * l1 + (1.0 - b) * l0)
            posts.append(posterior(b, l1, l0))
        sizes = [len(x) for x in probs]
        if int(np.prod(sizes, dtype=object)) <= max_outcomes:
            choice = np.indices(sizes).reshape(len(sizes), -1)
            weights = np.ones(choice.shape[1])
            for k, pr in enumerate(probs):
                weights = weights * pr[choice[k]]
        else:
            used_mc = True
            if uniforms is None:
                reach = rs + rm
                rr = np.arange(rrows.start, rrows.stop)[:, None]
                cc = np.arange(rcols.start, rcols.stop)[None, :]
                coverable = (oc_full[:, rrows, rcols].sum(axis=0) > 0) | (
                    (np.abs(rr - position[0]) <= reach) & (np.abs(cc - position[1]) <= reach))
                column = np.full(region_prior.shape, -1)
                column[coverable] = np.arange(int(coverable.sum()))  # row-major
                uniforms = rng.random((mc_samples, int(coverable.sum())))
            choice = np.empty((len(sizes), mc_samples), dtype=np.int64)
            for k, (pr, (r, c)) in enumerate(zip(probs, covered)):
                cum = np.cumsum(pr)
                choice[k] = np.minimum(np.searchsorted(cum, uniforms[:, column[r, c]] * cum[-1], side="right"), len(pr) - 1)
            weights = np.full(mc_samples, 1.0 / mc_samples)
        n = choice.shape[1]
        post = np.broadcast_to(region_prior, (n,) + region_prior.shape).copy()
        for k, (r, c) in enumerate(covered):
            post[:, r, c] = posts[k][choice[k]]
        nxt = transition_window(
            post, pi, z, offset=(urows.start - rrows.start, ucols.start - rcols.start),
            size=(urows.stop - urows.start, ucols.stop - ucols.start),
        )
        flat = nxt.reshape(n, -1)
        g0 = phi_cells(flat, oc, team)
        g1 = phi_cells(flat, oc1, team)
        delta = (g1 - g0).reshape(nxt.shape)
        inner = g0.sum(axis=1)[:, None] + _box_sums(
            delta, (urows.start, ucols.start), feasible_moves(p, rm, geo.shape), rs, geo.shape
        )
        second[m] = float(weights @ inner.min(axis=1))
    return first + xi * second, used_mc

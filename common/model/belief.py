"""Belief math: binary entropy, Bayes fusion, Phi, prediction and KL (pure numpy).

The belief is one independent Bernoulli parameter ``b_a`` per cell (the paper's
Remark on the independent Bernoulli model); arrays are float64 ``(rows, cols)``.
Entropy is binary and base 2 throughout, so Lemma KL holds exactly in bits.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from math import comb

import numpy as np

from common.kernels.compiled import kernels

Sensor = tuple[float, float]  # (p_d, p_f)
CAP = 1.0  # predictions are capped at probability 1 (see :func:`transition`)


def entropy(p: np.ndarray | float) -> np.ndarray:
    """Binary entropy ``h(p) = -p log2 p - (1-p) log2 (1-p)``, with ``h(0) = h(1) = 0``."""
    p = np.asarray(p, dtype=np.float64)
    q = 1.0 - p
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(p > 0.0, p * np.log2(p), 0.0)
        b = np.where(q > 0.0, q * np.log2(q), 0.0)
    return 0.0 - (a + b)  # not -(a + b): that is -0.0 at p = 0 and 1 (printed "-0.0"); equal elsewhere


def kl_bernoulli(p: np.ndarray | float, q: float) -> np.ndarray:
    """``D_KL(Bern(p) || Bern(q))`` in bits, with ``0 log 0 = 0`` (Lemma KL)."""
    p = np.asarray(p, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(p > 0.0, p * np.log2(p / q), 0.0)
        b = np.where(p < 1.0, (1 - p) * np.log2((1 - p) / (1 - q)), 0.0)
    return a + b


def bayes_update(b: np.ndarray | float, observation: int, *, pd: float, pf: float) -> np.ndarray:
    """One report on a cell, ``eq_posterior``.

    ``b(t|o=1) = p_d b / p_pd`` and ``b(t|o=0) = (1-p_d) b / (1-p_pd)`` with
    ``p_pd = p_d b + p_f (1-b)``. An outcome of probability 0 under the belief
    (e.g. o = 1 with b = 0 and p_f = 0) carries no usable evidence: the belief is
    left unchanged (the formula is 0/0 there).
    """
    b = np.asarray(b, dtype=np.float64)
    l1, l0 = (pd, pf) if observation else (1.0 - pd, 1.0 - pf)
    return posterior(b, l1, l0)


def posterior(b: np.ndarray | float, l1, l0) -> np.ndarray:
    """``b L1 / (b L1 + (1-b) L0)``: Bayes with likelihoods of the outcome given target / no target.

    Where the denominator is 0 (an impossible outcome) the prior is returned.
    """
    b = np.asarray(b, dtype=np.float64)
    num = b * l1
    den = num + (1.0 - b) * l0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), b)


def bayes_counts(b: np.ndarray | float, positives, covered, *, pd: float, pf: float) -> np.ndarray:
    """Homogeneous form (Lemma homo_prob): ``k`` positives among ``lambda`` reports.

    ``b~ = P_D(k) b / (P_D(k) b + P_F(k) (1-b))`` with ``P_D(k) = C(l,k) p_d^k (1-p_d)^(l-k)``
    (the binomial coefficients cancel). Equals applying :func:`bayes_update`
    ``lambda`` times, once per report.
    """
    k = np.asarray(positives, dtype=np.float64)
    lam = np.asarray(covered, dtype=np.float64)
    l1 = pd**k * (1.0 - pd) ** (lam - k)
    l0 = pf**k * (1.0 - pf) ** (lam - k)
    return posterior(b, l1, l0)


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


def phi(b: np.ndarray | float, sensors: Sequence[Sensor]) -> np.ndarray:
    """Expected posterior entropy of a cell covered by ``sensors``, ``eq_Phi_def``.

    ``Phi(lambda, b) = sum_k P_PD(k) h(b~(k))`` with ``P_PD(k) = b P_D(k) + (1-b) P_F(k)``;
    for heterogeneous sensors the sum runs over their joint outcomes.
    ``Phi(0, b) = h(b)``.
    """
    b = np.asarray(b, dtype=np.float64)
    l1, l0 = outcome_likelihoods(sensors)
    bb = b[..., None]
    prob = bb * l1 + (1.0 - bb) * l0
    return np.sum(prob * entropy(posterior(bb, l1, l0)), axis=-1)


def phi_homogeneous(lam: int, b: np.ndarray | float, *, pd: float, pf: float) -> np.ndarray:
    """``Phi(lambda, b)`` for ``lambda`` identical sensors, ``eq_Phi_def``."""
    return phi(b, [(pd, pf)] * int(lam))


def _feasible_sources(shape: tuple[int, int], dr: int, dc: int) -> tuple[slice, slice, slice, slice]:
    """(src rows, src cols, dst rows, dst cols) for cells a' with a' + (dr, dc) on the grid."""
    rows, cols = shape
    sr = slice(max(0, -dr), rows - max(0, dr))
    sc = slice(max(0, -dc), cols - max(0, dc))
    tr = slice(max(0, dr), rows - max(0, -dr))
    tc = slice(max(0, dc), cols - max(0, -dc))
    return sr, sc, tr, tc


def move_normaliser(pi: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``Z(a') = sum_y pi(y) [a' + y on the grid]``; ``pi`` may be ``(S, S)`` or ``(K, S, S)``."""
    pi = np.asarray(pi, dtype=np.float64)
    radius = (pi.shape[-1] - 1) // 2
    z = np.zeros(pi.shape[:-2] + tuple(shape))
    for i in range(pi.shape[-2]):
        for j in range(pi.shape[-1]):
            sr, sc, _, _ = _feasible_sources(shape, i - radius, j - radius)
            z[..., sr, sc] += pi[..., i, j][..., None, None]
    return z


def transition(post: np.ndarray, pi: np.ndarray) -> np.ndarray:
    """Prediction ``b(t+1) = T(b~(t), pi)``, ``eq_transition``.

    ``b_a(t+1) = sum_{a' + y = a} b~_{a'} pi~^{a'}(y)`` where ``pi~^{a'}`` is ``pi``
    restricted to the moves feasible at ``a'`` and renormalised. ``pi[dr + r][dc + r]``
    is the probability of displacement ``(dr, dc)``. ``post`` is ``(..., rows, cols)``;
    ``pi`` is ``(S, S)`` or a stack ``(K, S, S)``, giving a stack ``(K, ..., rows, cols)``
    of predictions. If no feasible move has positive probability at a cell the
    target is taken to stay there.

    A gap in the paper, closed here: ``eq_transition`` moves *independent*
    Bernoulli parameters, and a cell can receive more than one unit of
    incoming weight (a boundary cell under renormalisation, or the cell a drift
    points at), so the sum can exceed 1. A probability cannot, so the result is
    capped at 1 (:data:`CAP`). Without capping the belief sum is preserved
    exactly up to rounding; with it, only when no cell overflows. Lemma target
    (entropy does not drop) likewise needs every cell's incoming weight to be at
    most 1 and the belief's support away from the border: at the border the
    renormalised walk is not doubly stochastic, and the prediction of the flat
    0.5 belief has *lower* entropy than the belief (its corners drop to 0.35).
    """
    post = np.asarray(post, dtype=np.float64)
    pi = np.asarray(pi, dtype=np.float64)
    plan = _transition_plan(pi.tobytes(), pi.shape, tuple(post.shape[-2:]), post.ndim)
    lead = pi.shape[:-2]
    if post.ndim == 2:  # the compiled loop, same arithmetic
        grid = np.ascontiguousarray(post)
        if not grid.flags.writeable:  # one array type for the compiled loop
            grid = grid.copy()
        out = kernels.transition_kernel(grid, plan.stack, plan.z_stack, plan.positive_stack, plan.all_positive, CAP)
        return out.reshape(lead + post.shape)
    if plan.all_positive:
        q = post / plan.z
        out = np.zeros(lead + post.shape)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.where(plan.positive, post / plan.z_safe, 0.0)
        out = np.where(plan.positive, 0.0, post)
        out = np.broadcast_to(out, lead + post.shape).copy()
    for wb, (sr, sc, tr, tc) in plan.terms:
        out[..., tr, tc] += wb * q[..., sr, sc]
    return np.minimum(out, CAP)


@dataclass(frozen=True)
class _TransitionPlan:
    """What :func:`transition` needs besides the belief, for one ``pi`` (stack) and grid shape."""

    z: np.ndarray  # move_normaliser, shaped to broadcast against the belief
    positive: np.ndarray  # z > 0
    all_positive: bool
    z_safe: np.ndarray  # z where positive, else 1
    terms: tuple  # (weight, slices) for every displacement with some positive weight
    stack: np.ndarray  # pi as a (K, S, S) stack, for the compiled loop
    z_stack: np.ndarray  # z as (K, rows, cols)
    positive_stack: np.ndarray


@lru_cache(maxsize=256)
def _transition_plan(pi_bytes: bytes, pi_shape: tuple[int, ...], shape: tuple[int, int], ndim: int) -> _TransitionPlan:
    pi = np.frombuffer(pi_bytes, dtype=np.float64).reshape(pi_shape)
    radius = (pi.shape[-1] - 1) // 2
    lead = pi.shape[:-2]
    z = move_normaliser(pi, shape).reshape(lead + (1,) * (ndim - 2) + tuple(shape))
    positive = z > 0.0
    terms = []
    for i in range(pi.shape[-2]):
        for j in range(pi.shape[-1]):
            w = pi[..., i, j]
            if not np.any(w):
                continue
            terms.append((w.reshape(lead + (1,) * ndim), _feasible_sources(shape, i - radius, j - radius)))
    stack = np.ascontiguousarray(pi.reshape((-1,) + pi.shape[-2:]))
    z_stack = np.ascontiguousarray(move_normaliser(stack, shape))
    return _TransitionPlan(
        z, positive, bool(positive.all()), np.where(positive, z, 1.0), tuple(terms), stack, z_stack, z_stack > 0.0,
    )


def total_entropy(b: np.ndarray) -> float:
    """``h(b) = sum_a h(b_a)``: total entropy of a belief grid in bits."""
    return float(np.sum(entropy(b)))


def fuse_report(
    belief: np.ndarray, cells: Sequence[tuple[int, int]], observations: Sequence[int], *, pd: float, pf: float
) -> np.ndarray:
    """Apply one searcher's report (one bit per covered cell) by ``eq_posterior``; returns a new grid."""
    out = np.array(belief, dtype=np.float64, copy=True)
    fuse_report_in_place(out, cells, observations, pd=pd, pf=pf)
    return out


def fuse_report_in_place(
    belief: np.ndarray, cells: Sequence[tuple[int, int]], observations: Sequence[int], *, pd: float, pf: float
) -> None:
    """:func:`fuse_report` writing into ``belief`` (a float64 grid) instead of a copy.

    Cell by cell in plain floats: the arithmetic of :func:`posterior`, without numpy's per-call cost on
    a coverage square of a few cells (the server fuses every report of every step).
    """
    for (r, c), o in zip(cells, observations):
        l1, l0 = (pd, pf) if o else (1.0 - pd, 1.0 - pf)
        b = float(belief[r, c])
        num = b * l1
        den = num + (1.0 - b) * l0
        belief[r, c] = num / den if den > 0.0 else b

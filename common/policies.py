"""Searcher and target policies (pure: numpy in, numpy out, explicit Generator).

Searchers:
- ``lookahead``: the paper's one-step lookahead best response on expected
  posterior entropy (``eq_lookahead_cost``) under the inertia / epsilon-greedy
  rule (``eq_action_update``). With ``xi = 0`` it is the weak searcher of Phase 1.
- ``greedy``: largest prior ``b_a`` over the new coverage, ties by the sum of ``b``.
- ``max_coverage``: most cells no other searcher covered at ``t-1``, ties toward
  the cells covered least often so far.
All remaining ties go to the first move in the fixed move order of
:mod:`common.geometry`. The two baselines are the paper's plain heuristics: they
do not use inertia or exploration.

Targets: ``random`` (uniform feasible move), ``max_distance`` (maximise the
minimum Chebyshev distance to the searchers' last known positions, ties drawn
uniformly from the target's policy stream) and ``learned`` (see
:mod:`common.target_learning`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from common.belief import (
    entropy,
    move_normaliser_region,
    outcome_likelihoods,
    posterior,
    transition_window,
)
from common.geometry import Position, chebyshev, feasible_moves, window

SEARCHER_POLICIES = ("lookahead", "greedy", "max_coverage")
TARGET_POLICIES = ("learned", "random", "max_distance")


@dataclass(frozen=True)
class Team:
    """The searchers' sensor types: ``types[k] = (p_d, p_f)``; ``type_of[id] = k``."""

    types: tuple[tuple[float, float], ...]
    type_of: tuple[tuple[int, int], ...]  # (searcher id, type index), sorted by id

    @classmethod
    def from_sensors(cls, sensors: dict[int, tuple[float, float]]) -> "Team":
        types = tuple(sorted(set(sensors.values())))
        return cls(types=types, type_of=tuple((i, types.index(sensors[i])) for i in sorted(sensors)))

    def type_index(self, searcher_id: int) -> int:
        return dict(self.type_of)[searcher_id]

    def table(self, key: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """``(L1, L0)`` of the joint outcomes of a cell covered ``key[k]`` times by type ``k``."""
        return _table(self.types, key)


@lru_cache(maxsize=4096)
def _table(types: tuple[tuple[float, float], ...], key: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    sensors = [types[k] for k, n in enumerate(key) for _ in range(n)]
    return outcome_likelihoods(sensors)


@dataclass(frozen=True)
class SearchGeometry:
    shape: tuple[int, int]
    sensing_radius: int
    searcher_mobility: int
    target_mobility: int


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
        l1, l0 = team.table(key)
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
      over the window around each candidate ``p`` (DESIGN.md's first reading)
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
            l1, l0 = team.table(tuple(int(x) for x in counts[:, r, c]))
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
                uniforms = rng.random((mc_samples,) + region_prior.shape)
            choice = np.empty((len(sizes), mc_samples), dtype=np.int64)
            for k, (pr, (r, c)) in enumerate(zip(probs, covered)):
                cum = np.cumsum(pr)
                choice[k] = np.minimum(np.searchsorted(cum, uniforms[:, r, c] * cum[-1], side="right"), len(pr) - 1)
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


def inertia_mode(rng: np.random.Generator, *, beta: float, epsilon: float, n_moves: int) -> tuple[str, int]:
    """Draw the branch of ``eq_action_update``: ``("stay", -1)``, ``("explore", k)`` or ``("greedy", -1)``.

    With probability ``beta`` keep the previous coverage (stay); otherwise with
    probability ``epsilon`` a uniformly random feasible move ``k``; else greedy.
    """
    if rng.random() < beta:
        return "stay", -1
    if rng.random() < epsilon:
        return "explore", int(rng.integers(n_moves))
    return "greedy", -1


def greedy_choice(*, prior: np.ndarray, position: Position, geo: SearchGeometry) -> int:
    """Baseline ``greedy``: the move whose coverage has the largest ``b_a``, ties by the sum of ``b``.

    (The expected posterior equals the prior, so this maximises the highest
    expected posterior probability.)
    """
    best, best_key = 0, None
    for k, p in enumerate(feasible_moves(position, geo.searcher_mobility, geo.shape)):
        cells = prior[window(p, geo.sensing_radius, geo.shape)]
        key = (float(cells.max()), float(cells.sum()))
        if best_key is None or key > best_key:
            best, best_key = k, key
    return best


def max_coverage_choice(
    *, position: Position, others: list[Position], covered_so_far: np.ndarray, geo: SearchGeometry
) -> int:
    """Baseline ``max_coverage``: most cells of ``C(p)`` no other searcher covered at ``t-1``.

    Ties go to the coverage with the smallest count of past coverage
    (``covered_so_far``, all searchers, all earlier steps), then move order.
    """
    taken = np.zeros(geo.shape, dtype=bool)
    for q in others:
        taken[window(q, geo.sensing_radius, geo.shape)] = True
    best, best_key = 0, None
    for k, p in enumerate(feasible_moves(position, geo.searcher_mobility, geo.shape)):
        sl = window(p, geo.sensing_radius, geo.shape)
        key = (int((~taken[sl]).sum()), -int(covered_so_far[sl].sum()))
        if best_key is None or key > best_key:
            best, best_key = k, key
    return best


def random_target_move(position: Position, mobility: int, shape, rng: np.random.Generator) -> Position:
    """Target baseline ``random``: a uniformly random feasible move."""
    moves = feasible_moves(position, mobility, shape)
    return moves[int(rng.integers(len(moves)))]


def max_distance_target_move(
    position: Position, mobility: int, shape, searchers: list[Position], rng: np.random.Generator
) -> Position:
    """Target baseline ``max_distance``: maximise the minimum Chebyshev distance to the searchers.

    Ties are drawn uniformly (one integer draw from ``rng``).
    """
    moves = feasible_moves(position, mobility, shape)
    if not searchers:
        return moves[int(rng.integers(len(moves)))]
    score = [min(chebyshev(m, s) for s in searchers) for m in moves]
    top = max(score)
    best = [m for m, s in zip(moves, score) if s == top]
    return best[int(rng.integers(len(best)))]

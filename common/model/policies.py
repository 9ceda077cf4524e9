"""Searcher and target policies (pure: numpy in, numpy out, explicit Generator).

Searchers:
- ``lookahead``: the paper's one-step lookahead best response on expected
  posterior entropy (``eq_lookahead_cost``) under the inertia / epsilon-greedy
  rule (``eq_action_update``). With ``xi = 0`` it is the weak searcher of Phase 1.
- ``greedy``: largest prior ``b_a`` over the new coverage, ties by the sum of ``b``.
- ``max_coverage``: most cells no other searcher covered at ``t-1``, ties toward
  the cells covered least often so far.
- ``expected_peak``: largest expected peak ``E[max_a b~_a]`` one step ahead over its window, its own
  reports only (greedy's second reading: greedy maximises ``max_a E[b~_a] = max_a b_a``).
All remaining ties go to the first move in the fixed move order of
:mod:`common.model.geometry`; lookahead values equal up to rounding count as tied
(:func:`best_move`). The two baselines are the paper's plain heuristics: they
do not use inertia or exploration.

- ``random``: a uniformly random feasible move (one integer draw from the policy stream).

Targets: ``random`` (uniform feasible move), ``max_distance`` (maximise the
minimum Chebyshev distance to the searchers' last known positions, ties drawn
uniformly from the target's policy stream) and ``learned`` (see
:mod:`common.model.target_learning`).

Each is a class of the policy protocol (:mod:`common.model.protocol`, docs/policies.md):
:data:`SEARCHER_CLASSES` and :data:`TARGET_CLASSES` by config name.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from common.errors import ModelError
from common.kernels.compiled import kernels as kernel
from common.model.belief import outcome_likelihoods
from common.model.geometry import Position, chebyshev, feasible_moves, window
from common.model.protocol import SearcherView, TargetView
from common.model.strategies import sample_move


@dataclass(frozen=True)
class Team:
    """The searchers' sensor types: ``types[k] = (p_d, p_f)``; ``type_of[id] = k``."""

    types: tuple[tuple[float, float], ...]
    type_of: tuple[tuple[int, int], ...]  # (searcher id, type index), sorted by id

    @classmethod
    def of(cls, config: dict) -> Team:
        return cls.from_sensors({s["id"]: (s["pd"], s["pf"]) for s in config["searchers"]})

    @classmethod
    def from_sensors(cls, sensors: dict[int, tuple[float, float]]) -> Team:
        types = tuple(sorted(set(sensors.values())))
        return cls(types=types, type_of=tuple((i, types.index(sensors[i])) for i in sorted(sensors)))

    def type_index(self, searcher_id: int) -> int:
        return self._type_dict[searcher_id]

    @cached_property
    def _type_dict(self) -> dict[int, int]:
        return dict(self.type_of)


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

    @classmethod
    def of(cls, config: dict) -> SearchGeometry:
        return cls(tuple(config["grid"]), config["sensing_radius"], config["searcher_mobility"],
                   config["target_mobility"])


class _Tables:
    """The outcome tables ``(L1, L0)`` of coverage keys of one team, as padded arrays.

    A key counts the reports per sensor type on one cell; table 0 is the empty
    key. ``l1s[i, :n_out[i]]`` are the outcome likelihoods of table ``i``
    (:func:`common.model.belief.outcome_likelihoods`, the order the Monte Carlo draw
    uses), padded with zeros (outcomes of probability 0 add nothing to ``Phi``).
    """

    def __init__(self, types: tuple[tuple[float, float], ...]):
        self.types = types
        self.index: dict[tuple[int, ...], int] = {}
        self._rows: list[tuple[np.ndarray, np.ndarray]] = []
        self.l1s = self.l0s = self.n_out = self.tab = None
        self._add([(0,) * len(types)])

    def _add(self, keys) -> None:
        for key in keys:
            if key not in self.index:
                self.index[key] = len(self._rows)
                self._rows.append(_table(self.types, key))
        width = max(len(l1) for l1, _ in self._rows)
        self.l1s = np.zeros((len(self._rows), width))
        self.l0s = np.zeros((len(self._rows), width))
        self.n_out = np.array([len(l1) for l1, _ in self._rows], dtype=np.int64)
        for i, (l1, l0) in enumerate(self._rows):
            self.l1s[i, : len(l1)] = l1
            self.l0s[i, : len(l0)] = l0
        # One array for the compiled kernels: [n, H1, H0, L1 (width), L0 (width)] per table.
        self.tab = np.zeros((len(self._rows), 3 + 2 * width))
        self.tab[:, 0] = self.n_out
        self.tab[:, 1] = [_outcome_entropy(l1) for l1, _ in self._rows]
        self.tab[:, 2] = [_outcome_entropy(l0) for _, l0 in self._rows]
        self.tab[:, 3 : 3 + width] = self.l1s
        self.tab[:, 3 + width :] = self.l0s

    def homogeneous_ids(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sensor type: the table indices of ``counts`` reports per cell, and of one more (``ids``)."""
        top = int(counts.max(initial=0)) + 1
        if top >= len(self._rows) or self.index.get((top,)) != top:
            self._add([(k,) for k in range(top + 1)])
        return counts, counts + 1

    def ids(self, counts: np.ndarray) -> np.ndarray:
        """Table index of every cell of ``counts`` (``(types, ...)`` report counts)."""
        n_types = counts.shape[0]
        if n_types == 1:  # homogeneous: keys (0,), (1,), ... get indices 0, 1, ... in order
            top = int(counts.max(initial=0))
            if top >= len(self._rows) or self.index.get((top,)) != top:
                self._add([(k,) for k in range(top + 1)])
            return counts[0].copy()
        base = int(counts.max(initial=0)) + 1
        codes = np.zeros(counts.shape[1:], dtype=np.int64)
        for k in range(n_types - 1, -1, -1):
            codes = codes * base + counts[k]
        uniq, inverse = np.unique(codes, return_inverse=True)
        keys = []
        for code in uniq.tolist():
            key = []
            for _ in range(n_types):
                code, digit = divmod(code, base)
                key.append(digit)
            keys.append(tuple(key))
        if any(key not in self.index for key in keys):
            self._add(keys)
        return np.array([self.index[key] for key in keys], dtype=np.int64)[inverse.reshape(codes.shape)]


def _outcome_entropy(p: np.ndarray) -> float:
    """``-sum_j p_j log2 p_j`` with ``0 log 0 = 0``."""
    q = p[p > 0.0]
    return float(-np.sum(q * np.log2(q)))


@lru_cache(maxsize=64)
def _tables_for(types: tuple[tuple[float, float], ...]) -> _Tables:
    return _Tables(types)


@dataclass(frozen=True)
class _Local:
    """Everything a decision reads, on the grid-clipped window of ``radius`` around the searcher."""

    r0: int
    c0: int
    r1: int
    c1: int
    prior: np.ndarray  # b on the window, C-contiguous float64
    oth_total: np.ndarray  # neighbours' reports per cell
    kid_oth: np.ndarray  # table of each cell's key (neighbours only)
    kid_plus: np.ndarray  # ... and with one more report of the own type
    tables: _Tables


def prior_region(prior: np.ndarray, origin: Position, rows: slice, cols: slice) -> np.ndarray:
    """The cells ``rows x cols`` (grid coordinates) of ``prior``, a window of the grid whose first cell is
    ``origin`` (``(0, 0)``: the whole grid); :class:`ModelError` if the window does not hold them all."""
    a0, b0 = rows.start - origin[0], cols.start - origin[1]
    a1, b1 = rows.stop - origin[0], cols.stop - origin[1]
    if a0 < 0 or b0 < 0 or a1 > prior.shape[0] or b1 > prior.shape[1]:
        raise ModelError(f"the prior window at {list(origin)} of shape {list(prior.shape)} does not hold the cells "
                         f"[{rows.start}:{rows.stop}, {cols.start}:{cols.stop}] the decision reads")
    return prior[a0:a1, b0:b1]


def _local(prior, position, own_type, others, team: Team, geo: SearchGeometry, radius: int,
           origin: Position = (0, 0)) -> _Local:
    rows, cols = geo.shape
    r0, r1 = max(position[0] - radius, 0), min(position[0] + radius + 1, rows)
    c0, c1 = max(position[1] - radius, 0), min(position[1] + radius + 1, cols)
    rs = geo.sensing_radius
    counts = np.zeros((len(team.types), r1 - r0, c1 - c0), dtype=np.int64)
    for (qr, qc), kind in others:
        a0, a1 = max(qr - rs, r0), min(qr + rs + 1, r1)
        b0, b1 = max(qc - rs, c0), min(qc + rs + 1, c1)
        if a0 < a1 and b0 < b1:
            counts[kind, a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] += 1
    tables = _tables_for(team.types)
    if len(team.types) == 1:  # homogeneous: the key (k,) has table index k (fewer numpy calls)
        oth_total = counts[0]
        kid_oth, kid_plus = tables.homogeneous_ids(oth_total)
    else:
        kid_oth = tables.ids(counts)
        counts[own_type] += 1
        kid_plus = tables.ids(counts)
        counts[own_type] -= 1
        oth_total = counts.sum(axis=0)
    local_prior = prior_region(prior, origin, slice(r0, r1), slice(c0, c1))
    return _Local(r0, c0, r1, c1, np.ascontiguousarray(local_prior, dtype=np.float64), oth_total,
                  kid_oth, kid_plus, tables)


def immediate_values(
    *,
    prior: np.ndarray,
    position: Position,
    own_type: int,
    others: list[tuple[Position, int]],
    team: Team,
    geo: SearchGeometry,
    origin: Position = (0, 0),
) -> np.ndarray:
    """First term of ``eq_lookahead_cost`` for every feasible move ``p`` (fixed move order).

    ``sum_{a in W(v)} Phi(lambda(a), b_a)`` over the window ``W(v)`` of radius
    ``r_s + r_ms`` around the current position ``v``, where ``lambda`` counts the
    new coverage ``C(p)`` and the neighbours' last coverage. This is the utility
    ``u_i`` and, alone, the weak searcher's value. ``prior`` may be a window of the grid whose first cell
    is ``origin`` (:func:`prior_region`).
    """
    loc = _local(prior, position, own_type, others, team, geo, geo.sensing_radius + geo.searcher_mobility, origin)
    return _immediate(loc, position, geo)


def _immediate(loc: _Local, position: Position, geo: SearchGeometry) -> np.ndarray:
    t = loc.tables
    return kernel.immediate_kernel(
        loc.prior, loc.r0, loc.c0, geo.shape[0], geo.shape[1], position[0], position[1],
        geo.sensing_radius, geo.searcher_mobility, loc.kid_oth, loc.kid_plus, t.tab,
    )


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
    origin: Position = (0, 0),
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
      so candidates are compared on the same samples. The draws are one array
      ``rng.random((mc_samples, n))``, one column per cell that some candidate
      can cover (covered by a neighbour, or within ``r_s + r_ms`` of ``v``) in
      row-major order over the region of radius ``r_s + 2 r_ms + r_mt``, taken
      once per decision and only if some candidate needs Monte Carlo; a covered
      cell's outcome in draw ``s`` is the first whose cumulative probability
      exceeds ``u * total``.

    The evaluation is local (cost independent of the grid size) and memoised;
    :mod:`common.kernels.lookahead` says how. ``tests/reference_lookahead.py`` is
    the plain enumeration it must equal.

    ``prior`` may be a window of the grid whose first cell is ``origin`` (protocol v2 sends each searcher
    the window of radius ``r_s + 2 r_ms + r_mt`` it reads: :mod:`common.model.neighbours`).

    Returns ``(values, used_monte_carlo)``.
    """
    rs, rm, rt = geo.sensing_radius, geo.searcher_mobility, geo.target_mobility
    loc = _local(prior, position, own_type, others, team, geo, rs + 2 * rm + rt, origin)
    first = _immediate(loc, position, geo)
    if xi == 0.0:
        return first, False
    t = loc.tables
    rows, cols = geo.shape
    sizes = kernel.outcome_counts(
        loc.r0, loc.c0, rows, cols, position[0], position[1], rs, rm, loc.oth_total, loc.kid_oth,
        loc.kid_plus, t.tab, int(max_outcomes),
    )
    use_mc = sizes > max_outcomes
    used_mc = bool(use_mc.any())
    if used_mc:
        reach = rs + rm  # cells some candidate's coverage C(p) holds
        coverable = loc.oth_total > 0
        coverable[max(position[0] - reach - loc.r0, 0) : position[0] + reach + 1 - loc.r0,
                  max(position[1] - reach - loc.c0, 0) : position[1] + reach + 1 - loc.c0] = True
        uniforms = rng.random((mc_samples, int(np.count_nonzero(coverable))))
    else:
        uniforms = _NO_UNIFORMS
    second = kernel.second_kernel(
        loc.prior, np.array(pi, dtype=np.float64, order="C"), loc.r0, loc.c0, rows, cols, position[0], position[1],
        rs, rm, rt,
        loc.oth_total, loc.kid_oth, loc.kid_plus, t.tab, use_mc, uniforms,
    )
    return first + xi * second, used_mc


_NO_UNIFORMS = np.empty((0, 1))


TIE_TOLERANCE = 1e-9  # values closer than this (relative, in bits) are ties


def best_move(values: np.ndarray) -> int:
    """Index of the smallest value; ties go to the first move in the fixed move order.

    Values within :data:`TIE_TOLERANCE` (relative to ``max(1, |min|)``) of the
    minimum count as tied, so that mirror-symmetric situations, whose values are
    equal in exact arithmetic but not after rounding, still follow the move
    order rather than the rounding of one implementation.
    """
    values = np.asarray(values, dtype=np.float64).tolist()  # a handful of moves: plain floats beat numpy calls
    low = min(values)
    tied = low + TIE_TOLERANCE * max(1.0, abs(low))
    return next(i for i, value in enumerate(values) if value <= tied)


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


def greedy_choice(*, prior: np.ndarray, position: Position, geo: SearchGeometry, origin: Position = (0, 0)) -> int:
    """Baseline ``greedy``: the move whose coverage has the largest ``b_a``, ties by the sum of ``b``.

    (The expected posterior equals the prior, so this maximises the highest
    expected posterior probability.) ``prior``: the grid, or a window of it whose first cell is ``origin``.
    """
    best, best_key = 0, None
    for k, p in enumerate(feasible_moves(position, geo.searcher_mobility, geo.shape)):
        cells = prior_region(prior, origin, *window(p, geo.sensing_radius, geo.shape))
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


def expected_peak(window_prior: np.ndarray, covered: np.ndarray, *, pd: float, pf: float) -> float:
    """``E[max_a b~_a]`` over ``window_prior`` when the cells of the boolean mask ``covered`` each get one report
    (``eq_posterior``; under the per-cell Bernoulli belief the reports are independent, cell ``a`` positive with
    ``P1 = p_d b_a + p_f (1 - b_a)``). Exact: the max's CDF is the product of the cells' two-point CDFs."""
    fixed = window_prior[~covered]
    floor = float(fixed.max()) if fixed.size else 0.0
    cells = []  # per covered cell: (value if positive, its probability, value if negative)
    for b in window_prior[covered].tolist():
        p1 = pd * b + pf * (1.0 - b)
        up = pd * b / p1 if p1 > 0.0 else b
        down = (1.0 - pd) * b / (1.0 - p1) if p1 < 1.0 else b
        cells.append((up, p1, down))
    values = sorted({floor, *(v for up, _, down in cells for v in (up, down) if v >= floor)})
    expected, below = 0.0, 0.0
    for v in values:  # P(max <= v) = prod_a P(b~_a <= v), every fixed cell being <= floor <= v
        cdf = 1.0
        for up, p1, down in cells:
            cdf *= (1.0 if up <= v else 1.0 - p1) if down <= v else (p1 if up <= v else 0.0)
        expected += v * (cdf - below)
        below = cdf
    return expected


def expected_peak_choice(*, prior: np.ndarray, position: Position, geo: SearchGeometry, pd: float, pf: float,
                         origin: Position = (0, 0)) -> int:
    """Baseline ``expected_peak``: the move whose own reports give the largest :func:`expected_peak` over the
    cells any of its next coverages can reach (radius ``r_s + r_ms`` around ``position``, the belief radius, so a
    window of ``prior`` whose first cell is ``origin`` decides as the grid does), ties by the sum of ``b`` over
    the coverage, then move order."""
    reach_rows, reach_cols = window(position, geo.sensing_radius + geo.searcher_mobility, geo.shape)
    region = prior_region(prior, origin, reach_rows, reach_cols)
    best, best_key = 0, None
    for k, p in enumerate(feasible_moves(position, geo.searcher_mobility, geo.shape)):
        rs, cs = window(p, geo.sensing_radius, geo.shape)
        covered = np.zeros(region.shape, dtype=bool)
        covered[rs.start - reach_rows.start:rs.stop - reach_rows.start,
                cs.start - reach_cols.start:cs.stop - reach_cols.start] = True
        key = (expected_peak(region, covered, pd=pd, pf=pf), float(region[covered].sum()))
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


# ---------------------------------------------------------------- the built-ins as protocol classes


class Lookahead:
    """``lookahead``: :func:`lookahead_values` under the inertia / epsilon-greedy rule (``eq_action_update``)."""

    def __init__(self, *, config: dict, searcher_id: int):
        self.geo, self.team = SearchGeometry.of(config), Team.of(config)
        self.own_type = self.team.type_index(searcher_id)
        self.beta, self.epsilon, self.xi = config["beta"], config["epsilon"], config["xi"]
        self.max_outcomes = config["lookahead"]["max_outcomes"]
        self.mc_samples = config["lookahead"]["mc_samples"]
        self.mode: tuple[str, int] = ("stay", -1)
        self.last_values: np.ndarray | None = None  # the values of its last lookahead (the recording reads them)
        self.used_monte_carlo = False

    def begin_step(self, view: SearcherView, rng: np.random.Generator) -> None:
        self.mode = inertia_mode(rng, beta=self.beta, epsilon=self.epsilon, n_moves=len(view.moves))

    def decide(self, view: SearcherView, rng: np.random.Generator) -> Position:
        mode, k = self.mode
        if mode == "stay":
            return view.position
        if mode == "explore":
            return view.moves[k]
        type_index = self.team.type_index
        values, used_mc = lookahead_values(
            prior=view.prior, pi=view.pi, position=view.position, own_type=self.own_type,
            others=[(pos, type_index(j)) for j, pos in sorted(view.neighbours.items())],
            team=self.team, geo=self.geo, xi=self.xi, max_outcomes=self.max_outcomes,
            mc_samples=self.mc_samples, rng=rng, origin=view.origin,
        )
        self.used_monte_carlo |= used_mc
        self.last_values = values
        return view.moves[best_move(values)]


class Greedy:
    """``greedy``: :func:`greedy_choice` (no inertia, no exploration)."""

    def __init__(self, *, config: dict, searcher_id: int):
        self.geo = SearchGeometry.of(config)

    def decide(self, view: SearcherView, rng: np.random.Generator) -> Position:
        return view.moves[greedy_choice(prior=view.prior, position=view.position, geo=self.geo, origin=view.origin)]


class ExpectedPeak:
    """``expected_peak``: :func:`expected_peak_choice` with its own sensor (no inertia, no exploration)."""

    def __init__(self, *, config: dict, searcher_id: int):
        self.geo = SearchGeometry.of(config)
        entry = next(s for s in config["searchers"] if s["id"] == searcher_id)
        self.pd, self.pf = entry["pd"], entry["pf"]

    def decide(self, view: SearcherView, rng: np.random.Generator) -> Position:
        return view.moves[expected_peak_choice(prior=view.prior, position=view.position, geo=self.geo, pd=self.pd,
                                               pf=self.pf, origin=view.origin)]


class MaxCoverage:
    """``max_coverage``: :func:`max_coverage_choice` on the coverage history it keeps (its checkpoint state)."""

    def __init__(self, *, config: dict, searcher_id: int):
        self.geo = SearchGeometry.of(config)
        self.covered_so_far = np.zeros(self.geo.shape, dtype=np.int64)

    def begin_step(self, view: SearcherView, rng: np.random.Generator) -> None:
        rs, shape = self.geo.sensing_radius, self.geo.shape
        for pos in [view.position, *view.neighbours.values()]:
            self.covered_so_far[window(pos, rs, shape)] += 1

    def decide(self, view: SearcherView, rng: np.random.Generator) -> Position:
        return view.moves[max_coverage_choice(position=view.position, others=list(view.neighbours.values()),
                                              covered_so_far=self.covered_so_far, geo=self.geo)]

    def state(self) -> dict:
        return {"covered_so_far": self.covered_so_far.tolist()}

    def restore(self, state: dict) -> None:
        self.covered_so_far = np.array(state["covered_so_far"], dtype=np.int64)


class RandomWalk:
    """``random``: a uniformly random feasible move (one integer draw from the policy stream)."""

    def __init__(self, *, config: dict, searcher_id: int):
        pass

    def decide(self, view: SearcherView, rng: np.random.Generator) -> Position:
        return view.moves[int(rng.integers(len(view.moves)))]


class LearnedTarget:
    """``learned``: the strategy the Phase 1 value table picks on ``b(t)``, one move drawn from it."""

    reads = ("prior",)

    def __init__(self, *, config: dict, value):
        self.shape, self.value = tuple(config["grid"]), value

    def move(self, view: TargetView, rng: np.random.Generator) -> Position:
        return sample_move(self.value.pis[self.value.choose(view.prior)], view.position, self.shape, rng)


class RandomTarget:
    """``random``: :func:`random_target_move`."""

    reads = ()

    def __init__(self, *, config: dict):
        self.mobility, self.shape = config["target_mobility"], tuple(config["grid"])

    def move(self, view: TargetView, rng: np.random.Generator) -> Position:
        return random_target_move(view.position, self.mobility, self.shape, rng)


class MaxDistanceTarget:
    """``max_distance``: :func:`max_distance_target_move` from the searchers' last known positions."""

    reads = ("positions",)

    def __init__(self, *, config: dict):
        self.mobility, self.shape = config["target_mobility"], tuple(config["grid"])

    def move(self, view: TargetView, rng: np.random.Generator) -> Position:
        return max_distance_target_move(view.position, self.mobility, self.shape, list(view.searchers), rng)


SEARCHER_CLASSES = {"lookahead": Lookahead, "greedy": Greedy, "max_coverage": MaxCoverage, "random": RandomWalk,
                    "expected_peak": ExpectedPeak}
TARGET_CLASSES = {"learned": LearnedTarget, "random": RandomTarget, "max_distance": MaxDistanceTarget}

"""Phase 1 of Algorithm 1: the target's value over the average belief, and its use.

State: the scalar average belief ``b-bar`` on a grid ``B_b`` of ``belief_points``
values in [0, 1]. Actions: the strategy family of :mod:`common.model.strategies`.
Immediate reward ``u(b-bar, pi) = -sum_a KL(T(b~, pi)_a || b-bar)`` (Lemma KL).

Prediction keeps the belief sum, and under the searchers' subjective model the
expected posterior sum equals the prior sum, so the next average
``b-hat(b-bar, pi)`` can only be learned from simulated steps in which a real
target follows ``pi``. Training therefore runs episodes of the weak searcher
(``xi = 0`` lookahead, inertia and exploration on) against a target that follows
the strategy under test: at every visited posterior ``b~`` with mean ``b-bar``
and for every ``pi`` in the family it computes the reward exactly and simulates
one branch step (target moves by ``pi``, weak searchers move on ``T(b~, pi)``,
sense and fuse) to observe the next average. Episodes start from flat beliefs
spread over (0, 1) so that every part of ``B_b`` is visited; samples go to the
nearest grid point, and grid points never visited take the linear
interpolation of visited ones (flat beyond the ends). The episode continues
along a branch drawn uniformly. Then value iteration (``eq_target_bellman``)

    ``V(b-bar) <- max_pi [ R(b-bar, pi) + xi V~(b-hat(b-bar, pi)) ]``

with ``V~`` the linear interpolation of ``V`` on ``B_b``, until the sup-norm
change is below ``tolerance``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from common.kernels.compiled import kernels
from common.model.belief import CAP, _transition_plan, fuse_report, transition
from common.model.geometry import Position, coverage_cells, feasible_moves, start_positions
from common.model.policies import SearchGeometry, Team, best_move, immediate_values, inertia_mode
from common.model.strategies import sample_move, strategy_family

# Bump when the training procedure changes, so tables cached by an older build are not reused.
# 2: the KL sums are compiled (kernels.kl_sum_kernel), equal to rounding; 3: its log2 is fdlibm's polynomial
TRAINING_VERSION = 3

TRAINING_KEYS = (
    "grid", "sensing_radius", "searcher_mobility", "target_mobility", "searchers",
    "beta", "epsilon", "xi", "training",
)


def training_hash(config: dict) -> str:
    """Hash of the resolved config keys Phase 1 depends on (the cache key of the table)."""
    relevant = {key: config[key] for key in TRAINING_KEYS}
    relevant["searchers"] = [[s["pd"], s["pf"]] for s in config["searchers"]]
    relevant["training_version"] = TRAINING_VERSION
    blob = json.dumps(relevant, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class TargetValue:
    """The learned look-up tables: ``value[j]`` at ``grid[j]``; ``next_mean[j, k]`` and
    ``reward[j, k]`` for strategy ``k``; ``samples[j, k]`` how many simulated steps back them."""

    grid: np.ndarray
    value: np.ndarray
    next_mean: np.ndarray
    reward: np.ndarray
    samples: np.ndarray
    names: tuple[str, ...]
    pis: np.ndarray
    xi: float
    iterations: int
    config_hash: str

    def scores(self, belief: np.ndarray) -> np.ndarray:
        """Per strategy: ``-sum_a KL(T(b, pi)_a || mean b) + xi V~(b-hat(mean b, pi))`` (Algorithm 1).

        One compiled call (``kernels.score_kernel``) for a C-contiguous float64 grid, with the very
        same values as the numpy form below (:meth:`_scores_numpy`), which runs for anything else."""
        if type(belief) is np.ndarray and belief.dtype == np.float64 and belief.ndim == 2 and belief.flags.c_contiguous:
            args = self._score_args.get(belief.shape)
            if args is None:
                args = self._score_args[belief.shape] = _score_args(self, belief.shape)
            if args:
                if not belief.flags.writeable:  # one array type for the compiled call
                    belief = belief.copy()
                return kernels.score_kernel(belief, *args)
        return self._scores_numpy(belief)

    @cached_property
    def _score_args(self) -> dict:
        """Per grid shape: the arguments of ``kernels.score_kernel`` after the belief (``()``: numpy form)."""
        return {}

    def _scores_numpy(self, belief: np.ndarray) -> np.ndarray:
        mean = float(np.mean(belief))
        predicted = transition(belief, self.pis)  # (K, rows, cols)
        immediate = -kl_sum(predicted, mean)
        future = np.interp(_interp_rows(mean, self.grid, self.next_mean), self.grid, self.value)
        return immediate + self.xi * future

    def choose(self, belief: np.ndarray) -> int:
        """Index of the strategy the server (or the learned target) plays on ``belief``."""
        return int(self.scores(belief).argmax())  # as numpy.argmax (the method, without its dispatch)


def _score_args(value: TargetValue, shape: tuple[int, int]) -> tuple:
    """The arguments ``kernels.score_kernel`` takes after the belief, for ``value`` on grids of ``shape``;
    ``()`` where the compiled form does not apply (a value grid that is not strictly increasing and
    finite with at least 2 points, tables of other shapes, a strategy stack that is not ``(K, S, S)``)."""
    grid = np.ascontiguousarray(value.grid, dtype=np.float64)
    pis = np.asarray(value.pis)
    n_k = pis.shape[0] if pis.ndim == 3 else -1
    if (grid.ndim != 1 or grid.shape[0] < 2 or not np.all(np.isfinite(grid)) or not np.all(np.diff(grid) > 0.0)
            or pis.ndim != 3 or pis.dtype != np.float64 or np.shape(value.next_mean) != (grid.shape[0], n_k)
            or np.shape(value.value) != grid.shape):
        return ()
    plan = _transition_plan(pis.tobytes(), pis.shape, tuple(shape), 2)
    return (
        plan.stack.copy(), plan.z_stack.copy(), plan.positive_stack.copy(), plan.all_positive, CAP, grid.copy(),
        np.ascontiguousarray(value.next_mean, dtype=np.float64).copy(),
        np.ascontiguousarray(value.value, dtype=np.float64).copy(), float(value.xi),
    )


def _interp_rows(x: float, xp: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``[np.interp(x, xp, table[:, k]) for k]`` in one go (the same arithmetic as ``np.interp``)."""
    if x <= xp[0] or x >= xp[-1] or np.isnan(x):
        return np.array([np.interp(x, xp, table[:, k]) for k in range(table.shape[1])])
    j = int(np.searchsorted(xp, x, side="right")) - 1
    slope = (table[j + 1] - table[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + table[j]
    bad = np.isnan(out)  # as np.interp: on nan, interpolate from the right end of the interval
    if bad.any():
        out[bad] = (slope * (x - xp[j + 1]) + table[j + 1])[bad]
    return out


def kl_sum(predicted: np.ndarray, mean: float) -> np.ndarray:
    """``sum_a KL(predicted_a || mean)`` over the last two axes (Lemma KL); as
    ``kl_bernoulli(predicted, mean).sum(axis=(-2, -1))`` to rounding (compiled, for the server's
    and the target's choice every step)."""
    if mean <= 0.0 or mean >= 1.0:
        # Every cell equals the mean (sum preserved, values in [0, 1]): no divergence.
        return np.zeros(predicted.shape[:-2])
    lead = predicted.shape[:-2]
    stack = np.ascontiguousarray(predicted, dtype=np.float64).reshape((-1, predicted.shape[-2] * predicted.shape[-1]))
    return kernels.kl_sum_kernel(stack, float(mean)).reshape(lead)


def value_iteration(
    grid: np.ndarray, reward: np.ndarray, next_mean: np.ndarray, *, xi: float, tolerance: float,
    max_iterations: int,
) -> tuple[np.ndarray, int]:
    """Iterate ``eq_target_bellman`` to a sup-norm change below ``tolerance``; returns ``(V, iterations)``."""
    value = np.zeros(len(grid))
    for iteration in range(1, max_iterations + 1):
        future = np.interp(next_mean, grid, value)  # (J, K)
        new = np.max(reward + xi * future, axis=1)
        change = float(np.max(np.abs(new - value)))
        value = new
        if change < tolerance:
            return value, iteration
    return value, max_iterations


def _weak_step(
    *, posterior_belief: np.ndarray, pi: np.ndarray, target: Position, searchers: list[Position],
    team: Team, types: list[int], sensors: list[tuple[float, float]], geo: SearchGeometry,
    beta: float, epsilon: float, rng: np.random.Generator,
) -> tuple[np.ndarray, Position, list[Position]]:
    """One simulated step: predict with ``pi``, the target follows ``pi``, weak searchers move, sense, fuse."""
    prior = transition(posterior_belief, pi)
    target = sample_move(pi, target, geo.shape, rng)
    moved = []
    for i, pos in enumerate(searchers):
        moves = feasible_moves(pos, geo.searcher_mobility, geo.shape)
        mode, k = inertia_mode(rng, beta=beta, epsilon=epsilon, n_moves=len(moves))
        if mode == "stay":
            moved.append(pos)
        elif mode == "explore":
            moved.append(moves[k])
        else:
            others = [(q, types[j]) for j, q in enumerate(searchers) if j != i]
            values = immediate_values(prior=prior, position=pos, own_type=types[i], others=others, team=team, geo=geo)
            moved.append(moves[best_move(values)])
    belief = prior
    for i, pos in enumerate(moved):
        cells = coverage_cells(pos, geo.sensing_radius, geo.shape)
        pd, pf = sensors[i]
        obs = [int(rng.random() < (pd if cell == target else pf)) for cell in cells]
        belief = fuse_report(belief, cells, obs, pd=pd, pf=pf)
    return belief, target, moved


def train_target_value(config: dict, *, progress: Callable[[int, int], None] | None = None) -> TargetValue:
    """Phase 1 for a resolved config (see the module docstring); deterministic in ``training.seed``."""
    tr = config["training"]
    shape = tuple(config["grid"])
    geo = SearchGeometry(shape, config["sensing_radius"], config["searcher_mobility"], config["target_mobility"])
    sensors = [(s["pd"], s["pf"]) for s in config["searchers"]]
    team = Team.from_sensors({s["id"]: (s["pd"], s["pf"]) for s in config["searchers"]})
    types = [team.type_index(s["id"]) for s in config["searchers"]]
    names, pis = strategy_family(config["target_mobility"])
    n_points = int(tr["belief_points"])
    grid = np.linspace(0.0, 1.0, n_points)
    reward_sum = np.zeros((n_points, len(names)))
    next_sum = np.zeros((n_points, len(names)))
    samples = np.zeros((n_points, len(names)), dtype=np.int64)
    rng = np.random.default_rng(np.random.SeedSequence(int(tr["seed"])))
    episodes, steps = int(tr["episodes"]), int(tr["steps"])
    for episode in range(episodes):
        level = (episode + 0.5) / episodes
        belief = np.full(shape, level)
        target = (int(rng.integers(shape[0])), int(rng.integers(shape[1])))
        searchers = start_positions(len(sensors), shape)
        for _ in range(steps):
            mean = float(belief.mean())
            j = int(np.rint(mean * (n_points - 1)))
            predicted = transition(belief, pis)
            reward_sum[j] += -kl_sum(predicted, mean)
            branches = []
            for k in range(len(names)):
                branch = _weak_step(
                    posterior_belief=belief, pi=pis[k], target=target, searchers=searchers, team=team,
                    types=types, sensors=sensors, geo=geo, beta=config["beta"], epsilon=config["epsilon"], rng=rng,
                )
                next_sum[j, k] += float(branch[0].mean())
                branches.append(branch)
            samples[j] += 1
            belief, target, searchers = branches[int(rng.integers(len(names)))]
        if progress is not None:
            progress(episode + 1, episodes)
    visited = samples[:, 0] > 0
    reward = np.zeros_like(reward_sum)
    next_mean = np.zeros_like(next_sum)
    for k in range(len(names)):
        r = reward_sum[visited, k] / samples[visited, k]
        n = next_sum[visited, k] / samples[visited, k]
        reward[:, k] = np.interp(grid, grid[visited], r)
        next_mean[:, k] = np.interp(grid, grid[visited], n)
    value, iterations = value_iteration(
        grid, reward, next_mean, xi=config["xi"], tolerance=float(tr["tolerance"]),
        max_iterations=int(tr["max_iterations"]),
    )
    return TargetValue(
        grid=grid, value=value, next_mean=next_mean, reward=reward, samples=samples, names=names,
        pis=np.array(pis), xi=float(config["xi"]), iterations=iterations, config_hash=training_hash(config),
    )

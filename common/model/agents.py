"""The three roles as pure state machines, shared by ``mts sim`` and the processes.

A process is a thin shell around one of these: it decodes messages, calls the
methods below in the order of docs/ARCHITECTURE.md, "One step", and encodes the results. The
in-process simulator (:mod:`common.model.sim`) calls the very same methods, which is
why both paths give byte-identical traces for one seed.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from common.errors import ModelError
from common.model.belief import entropy, fuse_report_in_place, transition
from common.model.config import TRUTH_STRATEGIES
from common.model.detection import argmax_cell, detection, peak_cell
from common.model.geometry import Position, coverage_cells, feasible_moves, start_positions, window
from common.model.policies import (
    SearchGeometry,
    Team,
    best_move,
    greedy_choice,
    inertia_mode,
    lookahead_values,
    max_coverage_choice,
    max_distance_target_move,
    random_target_move,
)
from common.model.records import step_record
from common.model.rng import get_state, set_state
from common.model.strategies import sample_move, strategy_family, uniform_strategy
from common.model.target_learning import TargetValue


def geometry_of(config: dict) -> SearchGeometry:
    return SearchGeometry(
        tuple(config["grid"]), config["sensing_radius"], config["searcher_mobility"], config["target_mobility"]
    )


def team_of(config: dict) -> Team:
    return Team.from_sensors({s["id"]: (s["pd"], s["pf"]) for s in config["searchers"]})


def initial_belief(config: dict) -> np.ndarray:
    ib = config["initial_belief"]
    if isinstance(ib, list):
        return np.array(ib, dtype=np.float64)
    return np.full(tuple(config["grid"]), float(ib))


def initial_positions(config: dict) -> dict[int, Position]:
    ids = [s["id"] for s in config["searchers"]]
    return dict(zip(ids, start_positions(len(ids), tuple(config["grid"]))))


class SearcherModel:
    """One searcher: decides its move, senses through presence answers and its own noise.

    Per step ``t >= 1``: :meth:`begin_step` (draws the inertia / exploration
    branch once), one or more :meth:`propose` calls (one per negotiation round,
    each given the others' latest positions or intents), :meth:`commit`; then
    :meth:`sense`. At ``t = 0`` the searcher senses from its start position.
    """

    def __init__(self, *, config: dict, searcher_id: int, policy_rng: np.random.Generator,
                 sensor_rng: np.random.Generator):
        self.config = config
        self.id = searcher_id
        entry = next(s for s in config["searchers"] if s["id"] == searcher_id)
        self.pd, self.pf = entry["pd"], entry["pf"]
        self.geo = geometry_of(config)
        self.team = team_of(config)
        self.own_type = self.team.type_index(searcher_id)
        self.policy = config["searcher_policy"]
        self.position: Position = initial_positions(config)[searcher_id]
        self.policy_rng = policy_rng
        self.sensor_rng = sensor_rng
        self.covered_so_far = np.zeros(self.geo.shape, dtype=np.int64)  # kept for max_coverage only
        self.used_monte_carlo = False
        self._mode: tuple[str, int] = ("stay", -1)
        self._prior: np.ndarray | None = None
        self._pi: np.ndarray | None = None
        self._origin: Position = (0, 0)
        self.last_values: np.ndarray | None = None

    def begin_step(self, *, prior: np.ndarray, pi: np.ndarray, others_prev: dict[int, Position],
                   origin: Position = (0, 0)) -> None:
        """Start step ``t >= 1`` with the broadcast ``b(t)``, its ``pi`` and the others' ``t-1`` positions.

        ``prior`` is the grid, or the window of it whose first cell is ``origin`` (protocol v2: the window
        the decision reads, :func:`common.model.neighbours.belief_radius`); ``others_prev``: the neighbours
        whose coverage can touch the decision (any superset gives the same decision)."""
        if self.policy == "max_coverage":  # the one policy that reads the coverage history
            rs = self.geo.sensing_radius
            for pos in [self.position, *others_prev.values()]:
                self.covered_so_far[window(pos, rs, self.geo.shape)] += 1
        self._prior, self._pi, self._origin = prior, pi, origin
        n_moves = len(feasible_moves(self.position, self.geo.searcher_mobility, self.geo.shape))
        if self.policy == "lookahead":
            self._mode = inertia_mode(
                self.policy_rng, beta=self.config["beta"], epsilon=self.config["epsilon"], n_moves=n_moves
            )
        else:
            self._mode = ("greedy", -1)

    def propose(self, others: dict[int, Position]) -> Position:
        """The move this searcher would make given the others' positions (or intents)."""
        moves = feasible_moves(self.position, self.geo.searcher_mobility, self.geo.shape)
        mode, k = self._mode
        if mode == "stay":
            return self.position
        if mode == "explore":
            return moves[k]
        if self.policy == "greedy":
            return moves[greedy_choice(prior=self._prior, position=self.position, geo=self.geo, origin=self._origin)]
        if self.policy == "max_coverage":
            return moves[max_coverage_choice(
                position=self.position, others=list(others.values()), covered_so_far=self.covered_so_far, geo=self.geo
            )]
        values, used_mc = lookahead_values(
            prior=self._prior, pi=self._pi, position=self.position, own_type=self.own_type,
            others=[(pos, self.team.type_index(j)) for j, pos in sorted(others.items())],
            team=self.team, geo=self.geo, xi=self.config["xi"],
            max_outcomes=self.config["lookahead"]["max_outcomes"],
            mc_samples=self.config["lookahead"]["mc_samples"], rng=self.policy_rng, origin=self._origin,
        )
        self.used_monte_carlo |= used_mc
        self.last_values = values
        return moves[best_move(values)]

    def commit(self, position: Position) -> None:
        self.position = position

    def coverage(self) -> tuple[Position, ...]:
        return coverage_cells(self.position, self.geo.sensing_radius, self.geo.shape)

    def sense(self, presence: list[int]) -> list[int]:
        """Noisy bits for the coverage cells: 1 w.p. ``p_d`` where the target is, ``p_f`` elsewhere."""
        draws = self.sensor_rng.random(len(presence))
        rate = np.where(np.asarray(presence, dtype=bool), self.pd, self.pf)
        return (draws < rate).astype(np.int64).tolist()

    def state(self) -> dict:
        return {
            "position": list(self.position), "policy_rng": get_state(self.policy_rng),
            "sensor_rng": get_state(self.sensor_rng), "covered_so_far": self.covered_so_far.tolist(),
        }

    def restore(self, state: dict) -> None:
        self.position = tuple(state["position"])
        set_state(self.policy_rng, state["policy_rng"])
        set_state(self.sensor_rng, state["sensor_rng"])
        self.covered_so_far = np.array(state["covered_so_far"], dtype=np.int64)


class TargetModel:
    """The adversary: owns the true position, moves by its policy, answers presence."""

    def __init__(self, *, config: dict, start_rng: np.random.Generator, policy_rng: np.random.Generator,
                 value: TargetValue | None):
        self.config = config
        self.geo = geometry_of(config)
        self.policy = config["target_policy"]
        if self.policy == "learned" and value is None:
            raise ModelError("the learned target needs the Phase 1 value table")
        self.value = value
        rows, cols = self.geo.shape
        self.position: Position = tuple(int(x) for x in divmod(int(start_rng.integers(rows * cols)), cols))
        self.policy_rng = policy_rng

    def move(self, *, prior: np.ndarray, searchers_prev: list[Position]) -> Position:
        """Move for step ``t >= 1`` (simultaneous with the searchers) and return the new cell."""
        mob, shape = self.geo.target_mobility, self.geo.shape
        if self.policy == "random":
            self.position = random_target_move(self.position, mob, shape, self.policy_rng)
        elif self.policy == "max_distance":
            self.position = max_distance_target_move(self.position, mob, shape, searchers_prev, self.policy_rng)
        else:
            pi = self.value.pis[self.value.choose(prior)]
            self.position = sample_move(pi, self.position, shape, self.policy_rng)
        return self.position

    def presence(self, cells) -> list[int]:
        return [int(tuple(cell) == self.position) for cell in cells]

    def state(self) -> dict:
        return {"position": list(self.position), "policy_rng": get_state(self.policy_rng)}

    def restore(self, state: dict) -> None:
        self.position = tuple(state["position"])
        set_state(self.policy_rng, state["policy_rng"])


class ServerModel:
    """Fusion, detection and prediction (Algorithm 1, Phase 2, server side)."""

    def __init__(self, *, config: dict, value: TargetValue):
        self.config = config
        self.geo = geometry_of(config)
        self.value = value
        self.sensors = {s["id"]: (s["pd"], s["pf"]) for s in config["searchers"]}
        self.prior = initial_belief(config)
        # b(0) is configured, not predicted: the broadcast for t = 0 carries the uniform walk.
        self.pi = uniform_strategy(config["target_mobility"])
        self.pi_name = "uniform"

    def step(self, *, t: int, reports: dict[int, tuple[Position, list[int] | None]], target: Position) -> dict:
        """Fuse the reports of step ``t`` in searcher-id order, detect, predict ``b(t+1)``; the step record.

        ``reports[id] = (position, bits)`` with bits ``None`` for a lost report
        (missing evidence, never negative evidence).
        """
        post = np.array(self.prior, dtype=np.float64, copy=True)
        entries = []
        for sid in sorted(reports):
            pos, bits = reports[sid]
            cells = coverage_cells(tuple(pos), self.geo.sensing_radius, self.geo.shape)
            if bits is not None:
                pd, pf = self.sensors[sid]
                fuse_report_in_place(post, cells, bits, pd=pd, pf=pf)
            entries.append({
                "id": sid, "pos": [int(pos[0]), int(pos[1])],
                "obs": None if bits is None else [[r, c, int(o)] for (r, c), o in zip(cells, bits)],
            })
        cell_entropy = entropy(post)
        detected, _ = detection(post, self.config["alpha"], rule=self.config["detection_rule"],
                                cell_entropy=cell_entropy)
        pi_name, pi_next = self.predict_with(post)
        record = step_record(
            t=t, searchers=entries, target=target, prior=self.prior, posterior=post, pi_next=pi_next,
            entropy=float(cell_entropy.sum()), max_cell_entropy=float(cell_entropy.max()),
            peak=peak_cell(post), detected=detected, argmax=list(argmax_cell(post)), pi_name=pi_name,
        )
        self.prior = transition(post, pi_next)
        self.pi, self.pi_name = pi_next, pi_name
        return record

    def predict_with(self, posterior: np.ndarray) -> tuple[str, np.ndarray]:
        """The strategy ``pi_next`` the server predicts ``b(t+1) = T(b~(t), pi_next)`` with, and its name.

        ``prediction = "learned"``: Algorithm 1's choice on ``b~(t)`` (:meth:`TargetValue.choose`);
        ``"truth"``: the strategy the target really plays (the uniform walk of the ``random`` target;
        config validation refuses it for the others); else the named strategy of the family, every step.
        """
        mode = self.config["prediction"]
        if mode == "learned":
            k = self.value.choose(posterior)
            return self.value.names[k], self.value.pis[k]
        name = TRUTH_STRATEGIES[self.config["target_policy"]] if mode == "truth" else mode
        return name, self._family[name]

    @cached_property
    def _family(self) -> dict[str, np.ndarray]:
        names, pis = strategy_family(self.config["target_mobility"])
        return dict(zip(names, pis))

    def state(self) -> dict:
        return {"prior": self.prior.tolist(), "pi": self.pi.tolist(), "pi_name": self.pi_name}

    def restore(self, state: dict) -> None:
        self.prior = np.array(state["prior"], dtype=np.float64)
        self.pi = np.array(state["pi"], dtype=np.float64)
        self.pi_name = state["pi_name"]

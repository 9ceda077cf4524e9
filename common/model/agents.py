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
from common.model.categorical import fuse_step_in_place
from common.model.config import TRUTH_STRATEGIES, belief_model
from common.model.detection import argmax_cell, detection, peak_cell
from common.model.geometry import Position, coverage_cells, feasible_moves, start_positions
from common.model.policies import SEARCHER_CLASSES, TARGET_CLASSES, LearnedTarget, SearchGeometry, Team
from common.model.protocol import SearcherView, TargetView, plugin_class, refusal
from common.model.records import step_record
from common.model.rng import get_state, set_state
from common.model.strategies import strategy_family, uniform_strategy
from common.model.target_learning import TargetValue


def geometry_of(config: dict) -> SearchGeometry:
    return SearchGeometry.of(config)


def team_of(config: dict) -> Team:
    return Team.of(config)


def initial_belief(config: dict) -> np.ndarray:
    """``b(0)``: the configured grid; under the categorical belief normalised to one distribution (a scalar
    ``initial_belief`` gives the uniform ``1 / C``; the config refuses a grid summing to 0)."""
    ib = config["initial_belief"]
    b = np.array(ib, dtype=np.float64) if isinstance(ib, list) else np.full(tuple(config["grid"]), float(ib))
    if belief_model(config) == "categorical":
        b = b / float(b.sum())
    return b


def initial_positions(config: dict) -> dict[int, Position]:
    ids = [s["id"] for s in config["searchers"]]
    return dict(zip(ids, start_positions(len(ids), tuple(config["grid"]))))


def searcher_policy_class(name: str) -> type:
    """The class of a config's ``searcher_policy``: a built-in, else a plug-in (:mod:`common.model.protocol`)."""
    return SEARCHER_CLASSES.get(name) or plugin_class("searcher", name)


def target_policy_class(name: str) -> type:
    return TARGET_CLASSES.get(name) or plugin_class("target", name)


def target_reads(config: dict) -> tuple[str, ...]:
    """What the target's policy reads, hence what the server sends it: ``prior`` and / or ``positions``."""
    return target_policy_class(config["target_policy"]).reads


class SearcherModel:
    """One searcher: decides its move by its policy, senses through presence answers and its own noise.

    Per step ``t >= 1``: :meth:`begin_step` (the policy's ``begin_step``: the lookahead draws the inertia /
    exploration branch once), one or more :meth:`propose` calls (one per negotiation round,
    each given the others' latest positions or intents: the policy's ``decide``), :meth:`commit`; then
    :meth:`sense`. At ``t = 0`` the searcher senses from its start position. A move that is not one of
    the feasible moves is refused: the searcher stays, and :attr:`refusal` says why until the next propose.
    """

    def __init__(self, *, config: dict, searcher_id: int, policy_rng: np.random.Generator,
                 sensor_rng: np.random.Generator):
        self.config = config
        self.id = searcher_id
        entry = next(s for s in config["searchers"] if s["id"] == searcher_id)
        self.pd, self.pf = entry["pd"], entry["pf"]
        self.geo = geometry_of(config)
        self.policy = config["searcher_policy"]
        self.use(searcher_policy_class(self.policy)(config=config, searcher_id=searcher_id))
        self.position: Position = initial_positions(config)[searcher_id]
        self.policy_rng = policy_rng
        self.sensor_rng = sensor_rng
        self.refusal: str | None = None
        self.refused_moves = 0
        self._view = SearcherView((0, 0), (), _EMPTY, (0, 0), _EMPTY, {})
        self._round = 0

    def use(self, policy) -> None:
        """Decide by ``policy``, an instance of the searcher policy protocol (the PettingZoo env's actions)."""
        self.impl = policy
        self._begin = getattr(policy, "begin_step", None)
        self._decide = policy.decide

    @property
    def last_values(self) -> np.ndarray | None:
        """The lookahead's values of its last decision (None for the other policies)."""
        return getattr(self.impl, "last_values", None)

    @property
    def used_monte_carlo(self) -> bool:
        return getattr(self.impl, "used_monte_carlo", False)

    def begin_step(self, *, prior: np.ndarray, pi: np.ndarray, others_prev: dict[int, Position],
                   origin: Position = (0, 0)) -> None:
        """Start step ``t >= 1`` with the broadcast ``b(t)``, its ``pi`` and the others' ``t-1`` positions.

        ``prior`` is the grid, or the window of it whose first cell is ``origin`` (protocol v2: the window
        the decision reads, :func:`common.model.neighbours.belief_radius`); ``others_prev``: the neighbours
        whose coverage can touch the decision (any superset gives the same decision)."""
        prior = prior.view()
        prior.flags.writeable = False  # the policy reads it; in mts sim it is the server's own belief
        moves = feasible_moves(self.position, self.geo.searcher_mobility, self.geo.shape)
        self._view = view = SearcherView(self.position, moves, prior, origin, pi, others_prev, 0)
        self._round = 0
        if self._begin is not None:
            self._begin(view, self.policy_rng)

    def propose(self, others: dict[int, Position]) -> Position:
        """The move this searcher's policy makes given the others' positions (or intents) of this round."""
        base = self._view
        view = SearcherView(base.position, base.moves, base.prior, base.origin, base.pi, others, self._round)
        self._round += 1
        move = self._decide(view, self.policy_rng)
        try:
            move = view.moves[view.moves.index(move)]  # plain ints, whatever the policy returned
            self.refusal = None
        except (ValueError, TypeError):
            self.refusal = refusal(f"searcher {self.id}: policy {self.policy!r}", move, view)
            self.refused_moves += 1
            move = view.position
        return move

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
        state = getattr(self.impl, "state", None)
        return {
            "position": list(self.position), "policy_rng": get_state(self.policy_rng),
            "sensor_rng": get_state(self.sensor_rng), "policy": state() if state is not None else {},
        }

    def restore(self, state: dict) -> None:
        self.position = tuple(state["position"])
        set_state(self.policy_rng, state["policy_rng"])
        set_state(self.sensor_rng, state["sensor_rng"])
        restore = getattr(self.impl, "restore", None)
        if restore is not None:
            restore(state["policy"])


_EMPTY = np.empty((0, 0))


class TargetModel:
    """The adversary: owns the true position, moves by its policy, answers presence."""

    def __init__(self, *, config: dict, start_rng: np.random.Generator, policy_rng: np.random.Generator,
                 value: TargetValue | None):
        self.config = config
        self.geo = geometry_of(config)
        self.policy = config["target_policy"]
        cls = target_policy_class(self.policy)
        if cls is LearnedTarget:
            if value is None:
                raise ModelError("the learned target needs the Phase 1 value table")
            self.impl = cls(config=config, value=value)
        else:
            self.impl = cls(config=config)
        self.reads = cls.reads
        self.refusal: str | None = None
        rows, cols = self.geo.shape
        self.position: Position = tuple(int(x) for x in divmod(int(start_rng.integers(rows * cols)), cols))
        self.policy_rng = policy_rng

    def move(self, *, prior: np.ndarray, searchers_prev: list[Position]) -> Position:
        """Move for step ``t >= 1`` (simultaneous with the searchers) and return the new cell.

        A move that is not feasible is refused: the target stays, and :attr:`refusal` says why."""
        reads = self.reads
        if prior is not None and "prior" in reads:
            prior = prior.view()
            prior.flags.writeable = False
        view = TargetView(self.position, feasible_moves(self.position, self.geo.target_mobility, self.geo.shape),
                          prior if "prior" in reads else None,
                          tuple(searchers_prev) if "positions" in reads else ())
        move = self.impl.move(view, self.policy_rng)
        try:
            self.position = view.moves[view.moves.index(move)]
            self.refusal = None
        except (ValueError, TypeError):
            self.refusal = refusal(f"target policy {self.policy!r}", move, view)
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
        self.categorical = belief_model(config) == "categorical"
        # b(0) is configured, not predicted: the broadcast for t = 0 carries the uniform walk.
        self.pi = uniform_strategy(config["target_mobility"])
        self.pi_name = "uniform"

    def step(self, *, t: int, reports: dict[int, tuple[Position, list[int] | None]], target: Position) -> dict:
        """Fuse the reports of step ``t`` in searcher-id order, detect, predict ``b(t+1)``; the step record.

        ``reports[id] = (position, bits)`` with bits ``None`` for a lost report
        (missing evidence, never negative evidence).
        """
        post = np.array(self.prior, dtype=np.float64, copy=True)
        entries, step_reports = [], []
        for sid in sorted(reports):
            pos, bits = reports[sid]
            cells = coverage_cells(tuple(pos), self.geo.sensing_radius, self.geo.shape)
            if bits is not None:
                pd, pf = self.sensors[sid]
                if self.categorical:
                    step_reports.append((cells, bits, pd, pf))
                else:
                    fuse_report_in_place(post, cells, bits, pd=pd, pf=pf)
            entries.append({
                "id": sid, "pos": [int(pos[0]), int(pos[1])],
                "obs": None if bits is None else [[r, c, int(o)] for (r, c), o in zip(cells, bits)],
            })
        if step_reports:
            fuse_step_in_place(post, step_reports)  # Bayes over the target's cell, all reports at once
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

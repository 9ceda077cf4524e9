"""The in-process simulator: every role's model stepped in one process (the fast path).

Order of a step ``t`` (docs/ARCHITECTURE.md, "One step"): for ``t >= 1`` searchers and target
move simultaneously (searchers with ``negotiation_rounds`` rounds of intent
exchange); every searcher senses its coverage; the server fuses, detects and
predicts. ``t = 0`` senses at the start positions. The run ends at the first
detection or after ``max_steps`` steps.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from common.model.agents import SearcherModel, ServerModel, TargetModel
from common.model.neighbours import neighbour_sets, radii_of
from common.model.records import end_record
from common.model.rng import streams
from common.model.target_learning import TargetValue


class Simulation:
    def __init__(self, config: dict, value: TargetValue):
        self.config = config
        ids = [s["id"] for s in config["searchers"]]
        rngs = streams(config["seed"], ids)
        self.server = ServerModel(config=config, value=value)
        self.target = TargetModel(
            config=config, start_rng=rngs.target_start, policy_rng=rngs.target_policy, value=value
        )
        self.searchers = {
            sid: SearcherModel(
                config=config, searcher_id=sid, policy_rng=rngs.searcher_policy[sid],
                sensor_rng=rngs.searcher_sensor[sid],
            )
            for sid in sorted(ids)
        }
        self.decision_radius, _ = radii_of(config)

    def move(self, t: int) -> None:
        """Step ``t >= 1``'s moves. A searcher reads the neighbours that protocol v2 gives it
        (:func:`common.model.neighbours.neighbour_sets` on the positions of ``t - 1``), as the processes do."""
        prev = {sid: s.position for sid, s in self.searchers.items()}
        prior, pi = self.server.prior, self.server.pi
        peers = neighbour_sets({sid: (t - 1, p) for sid, p in prev.items()}, horizon=t - 1,
                               radius=self.decision_radius, mobility=self.config["searcher_mobility"])
        for sid, s in self.searchers.items():
            s.begin_step(prior=prior, pi=pi, others_prev={j: prev[j] for j in peers[sid]})
        intent = prev
        for _ in range(1 + self.config["negotiation_rounds"]):
            intent = {sid: s.propose({j: intent[j] for j in peers[sid]}) for sid, s in self.searchers.items()}
        self.target.move(prior=prior, searchers_prev=list(prev.values()))
        for sid, s in self.searchers.items():
            s.commit(intent[sid])

    def sense_and_fuse(self, t: int) -> dict:
        reports = {}
        for sid, s in self.searchers.items():
            cells = s.coverage()
            reports[sid] = (s.position, s.sense(self.target.presence(cells)))
        return self.server.step(t=t, reports=reports, target=self.target.position)

    def records(self, *, until: Callable[[dict], bool] | None = None) -> Iterator[dict]:
        """Yield every step record, then the end record.

        The run stops after the step whose record ``until`` holds for (default: the
        first detection), or at ``max_steps``. Going on past the detection changes
        nothing before it: no model reads ``alpha`` or the rule but the server's
        detection test, so one run that goes on can be scored for several readings
        (:mod:`common.model.readings`). The end record names the first detection.
        """
        detected_at = correct = None
        t = -1
        for t in range(self.config["max_steps"]):
            if t > 0:
                self.move(t)
            record = self.sense_and_fuse(t)
            yield record
            if record["detected"] and detected_at is None:
                detected_at, correct = t, record["peak"] == record["target"]
            if record["detected"] if until is None else until(record):
                break
        yield end_record(steps=t + 1, detected_at=detected_at, correct=correct)

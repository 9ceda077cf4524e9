"""What the server collects for one step: the members' reports and the target's truth, checked, and the
waits for them (:class:`common.net.recovery.Wait`: asked for again when late, with ``network.recover``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable

from common.contract.messages import Report, Truth, check_key_id, check_report, check_truth
from common.model.agents import geometry_of, initial_positions
from common.net.node import Endpoint
from common.net.recovery import Patience, Wait
from common.runtime.checkpoint import ServerCheckpoint

Ask = Callable[[Hashable, int], None]


class StepInbox:
    """The reports and the truth of step ``t`` as they come in, and the last known positions they update."""

    def __init__(self, node: Endpoint, config: dict, *, ids: list[int]):
        self.node = node
        self.geo = geometry_of(config)
        self.ids = ids
        start = initial_positions(config)
        self.last = {sid: (0, start[sid]) for sid in ids}  # last known (t, position)
        self.truth_last: tuple[int, tuple[int, int]] | None = None
        self.t = -1
        self.reports: dict[int, Report] = {}
        self.truth: Truth | None = None
        net = config["network"]
        recover_s = net["recover_ms"] / 1000.0
        # with network.recover, a report late by the usual wait is asked for again, and for the target's truth its
        # belief is sent again (which the target answers with its truth)
        self.report_patience = Patience(recover_s=recover_s) if net["recover"] else None
        self.truth_patience = Patience(recover_s=recover_s) if net["recover"] else None
        self.report_wait: Wait | None = None
        self.truth_wait: Wait | None = None
        self._waits_step = -1

    def restore(self, resume: ServerCheckpoint) -> None:
        """A resumed server: the positions of its checkpoint, and the step after it to do again (its reports and
        truth that come in while it waits for the members are taken, not refused)."""
        self.last = dict(resume.last)
        self.truth_last = resume.truth_last
        self.t = resume.t + 1

    def begin(self, t: int, members: list[int], *, alive: Callable[[], set[int]], ask_report: Ask, ask_truth: Ask,
              truth_askable: Callable[[], bool]) -> None:
        """The waits of step ``t`` for the reports of ``members`` (those still ``alive()``) and the truth
        (``truth_askable``: the truth can be asked for now); a broadcast of ``t`` sent again keeps them."""
        if self._waits_step == t:
            return
        self._waits_step = t
        now = time.monotonic()
        self.report_wait = Wait(lambda: [(t, j) for j in self.missing(alive())], now=now,
                                patience=self.report_patience, ask=ask_report, items=[(t, j) for j in members])
        self.truth_wait = Wait(lambda: ("truth",) if self.truth is None and truth_askable() else (), now=now,
                               patience=self.truth_patience, ask=ask_truth, items=["truth"])

    def missing(self, alive: set[int]) -> list[int]:
        """The live members whose report is not in (sorted)."""
        return [j for j in sorted(alive) if j not in self.reports]

    def on_report(self, key: str, payload: bytes, *, lost: set[int], recovered: bool = False) -> None:
        node = self.node
        taken = node.accept(lambda: self._report(key, payload))
        if taken is None:
            return
        key_id, msg = taken
        if not recovered and self.report_patience is not None:  # the publication: if after an answer, late
            self.report_patience.came_late((msg.t, msg.id))
        if msg.t < self.t or (msg.id in lost and msg.id in self.ids):
            node.late()
            return
        if msg.t > self.t:
            node.reject(f"report of searcher {msg.id} for step {msg.t}, the run is at step {self.t}")
            return
        if not node.valid(lambda: check_report(msg, key_id=key_id, ids=self.ids, shape=self.geo.shape,
                                               radius=self.geo.sensing_radius, mobility=self.geo.searcher_mobility,
                                               last=self.last.get(msg.id))):
            return
        if msg.id in self.reports:
            node.duplicate()
            return
        self.reports[msg.id] = msg
        if recovered:
            node.recovered()
        if self.report_wait is not None:
            self.report_wait.arrived((msg.t, msg.id), time.monotonic(), recovered=recovered)

    def _report(self, key: str, payload: bytes) -> tuple[int, Report]:
        key_id = self.node.keys.searcher_id(key)
        msg = Report.from_msgpack(payload)
        check_key_id(key_id, msg.id, "report")
        return key_id, msg

    def on_truth(self, payload: bytes) -> None:
        node = self.node
        msg = node.accept(lambda: Truth.from_msgpack(payload))
        if msg is None:
            return
        if msg.t < self.t:
            node.late()
            return
        if msg.t > self.t:
            node.reject(f"truth for step {msg.t}, the run is at step {self.t}")
            return
        if not node.valid(lambda: check_truth(msg, shape=self.geo.shape, mobility=self.geo.target_mobility,
                                              last=self.truth_last)):
            return
        if self.truth is not None:
            node.duplicate()
            return
        self.truth = msg
        if self.truth_wait is not None:
            asked = self.truth_wait.asked("truth")  # then it came for the belief sent again: not a sample
            if asked:
                node.recovered()
            self.truth_wait.arrived("truth", time.monotonic(), recovered=asked)

    def fold(self, t: int) -> dict[int, tuple]:
        """The step's reports for :meth:`ServerModel.step`, in id order (a missing one: missing evidence at the
        last known position); the last known positions updated."""
        reports = {}
        for sid in self.ids:
            msg = self.reports.get(sid)
            if msg is None:
                reports[sid] = (self.last[sid][1], None)
            else:
                reports[sid] = (msg.pos, list(msg.bits))
                self.last[sid] = (t, msg.pos)
        self.truth_last = (t, self.truth.pos)
        return reports

    def next_step(self) -> None:
        self.t, self.reports, self.truth = self.t + 1, {}, None

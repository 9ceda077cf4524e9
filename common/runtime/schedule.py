"""One fault schedule, two executors (docs/faults.md): which fault is due at the step the server reports.

A :class:`FaultSchedule` holds the faults of a faults file, one :class:`Fault` per thing to do, and
what has been done of them; :meth:`FaultSchedule.step` asks an :class:`Executor` to do what is due.
``mts run``'s launcher executes it with signals to its processes (:class:`common.runtime.launcher.Launcher`),
``mts compose`` with docker calls on its containers (:class:`common.runtime.compose_faults.ComposeRun`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from common.contract.faultsfile import ContainerFault, ProcessFault


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` done to ``of`` once the server reports step ``at_step``.

    ``of`` is a role's label (``searcher 1``) under ``mts run``, a service (``searcher-1``) under
    ``mts compose``. A fault with ``steps`` ends that many steps after the step its executor counts
    them from (:meth:`Executor.counts_from`); ``seconds`` is a kill's restart delay, a stall's length
    at every step, a partition's length. ``n`` is its place in the schedule.
    """

    n: int
    of: str
    kind: str  # kill, stall, pause, partition (mts run); kill, pause, disconnect (mts compose)
    at_step: int
    steps: int | None = None
    seconds: float | None = None


class Executor(Protocol):
    def can_take(self, fault: Fault) -> bool:
        """Whether ``fault.of`` can take a fault now (a process that has exited cannot: its faults wait)."""

    def begin(self, fault: Fault, t: int) -> None:
        """Start ``fault`` (at step ``t``)."""

    def again(self, fault: Fault, t: int) -> None:
        """A stall's later steps: stall again."""

    def counts_from(self, fault: Fault, t: int) -> int | None:
        """The step a begun fault's ``steps`` count from, or None if that is not known yet (ask again)."""

    def end(self, fault: Fault, t: int) -> None:
        """End ``fault``: its ``steps`` are over (or the run is)."""


class FaultSchedule:
    """The faults of a run, in the file's order, and which of them have begun, are counting, have ended."""

    def __init__(self, faults: Sequence[tuple[str, str, int, int | None, float | None]]):
        self.faults = tuple(Fault(n, *fault) for n, fault in enumerate(faults))
        self._begun: dict[int, int] = {}  # fault -> the step it began at
        self._counting: dict[int, int] = {}  # fault -> the step its steps count from
        self._ended: set[int] = set()

    def step(self, t: int, executor: Executor) -> None:
        """Do what is due at step ``t``: each fault's beginning, a stall's every step, the ends."""
        for fault in self.faults:
            n = fault.n
            if not executor.can_take(fault):
                continue
            if n not in self._begun:
                if t < fault.at_step:
                    continue
                self._begun[n] = t
                executor.begin(fault, t)
            elif fault.kind == "stall":
                executor.again(fault, t)
            if fault.steps is None or n in self._ended:
                continue
            if n not in self._counting:
                counts_from = executor.counts_from(fault, t)
                if counts_from is None:
                    continue
                self._counting[n] = counts_from
            if t >= self._counting[n] + fault.steps:
                self.mark_ended(fault)
                executor.end(fault, t)

    def begun(self, fault: Fault) -> bool:
        return fault.n in self._begun

    def mark_ended(self, fault: Fault) -> None:
        """``fault`` has ended (also when the run's end overtook it)."""
        self._ended.add(fault.n)

    def under_way(self) -> list[Fault]:
        """The faults with ``steps`` that began and have not ended."""
        return [f for f in self.faults if f.steps is not None and f.n in self._begun and f.n not in self._ended]


def process_schedule(entries: Sequence[ProcessFault]) -> FaultSchedule:
    """``mts run``'s schedule of ``[[process]]`` entries: per entry its kill, stall, pause and partition."""
    faults = []
    for e in entries:
        label = f"router {e.host}" if e.role == "router" else e.role if e.id is None else f"{e.role} {e.id}"
        if e.kill_at_step is not None:
            faults.append((label, "kill", e.kill_at_step, None, e.restart_after_s))
        if e.stall_ms is not None:
            faults.append((label, "stall", e.stall_from_step, None, e.stall_ms / 1000.0))
        if e.pause_at_step is not None:
            faults.append((label, "pause", e.pause_at_step, e.pause_steps, None))
        if e.partition_at_step is not None:
            faults.append((label, "partition", e.partition_at_step, None, e.partition_ms / 1000.0))
    return FaultSchedule(faults)


def container_schedule(entries: Sequence[ContainerFault]) -> FaultSchedule:
    """``mts compose``'s schedule of ``[[container]]`` entries (one fault each)."""
    return FaultSchedule([(e.service, e.kind, e.at_step, e.steps, e.restart_after_s) for e in entries])

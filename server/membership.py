"""The server's view of who is in the run (docs/ARCHITECTURE.md, "Membership"): pure, event in, state out.

A searcher is *handed* an id when it joins, *alive* once its liveliness token is seen
(a member: sent the broadcast, its report waited for), *lost* when its token goes. A lost
searcher comes back two ways: restarted, it joins again (*rejoining*) and its new token
makes it *back*; frozen or cut off past the lease, its token comes back (*back* at once).
Either way it is a member again from the next broadcast (:meth:`Membership.next_step`), not
in the step being collected. The target is one token: *target_alive*, and when it went
(*target_lost_at*) while the run waits for a restarted one.

The methods take an event and change the state; what the server must do besides (a line
to log, a rejection, the broadcast to send again) comes back as an :class:`Outcome`.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.contract.messages import JoinRequest
from common.errors import RunError


@dataclass(frozen=True)
class Outcome:
    """What a membership event asks of the server besides the change of state."""

    log: str | None = None  # a line to log
    reject: str | None = None  # the event was invalid: why
    rebroadcast: bool = False  # send the step's broadcast again (the target is back and waits for it)


NOTHING = Outcome()


class Membership:
    """The searchers ``ids`` and the target, as their joins and liveliness tokens come and go.

    ``awaited``: a resumed server's members of the step it does again (they join again too)."""

    def __init__(self, ids: list[int], *, awaited: tuple[int, ...] | None = None, lost: tuple[int, ...] = ()):
        self.ids = list(ids)
        self.alive: set[int] = set()
        self.lost: set[int] = set(lost)
        self.handed: set[int] = set()
        self.askers: dict[int, str] = {}  # searcher id -> the asker token of the process it was handed to
        self.rejoining: set[int] = set()  # lost searchers let join again (a restarted process)
        self.back: set[int] = set()  # ... whose token is back: counted again from the next broadcast
        self.awaited: set[int] | None = None if awaited is None else set(awaited)
        self.target_alive = False
        self.target_lost_at: float | None = None  # when the target's token went (None: it did not)
        self.finishing = False  # the run is over: Stop sent, the tokens are going

    # ------------------------------------------------------------ tokens
    def target_token(self, *, alive: bool, t: int, now: float, truth_in: bool) -> Outcome:
        """The target's token came (``alive``) or went while the server is at step ``t`` (``truth_in``: it
        has the target's truth of ``t``)."""
        back = alive and not self.target_alive and self.target_lost_at is not None
        self.target_alive = alive
        if not alive and t >= 0 and not self.finishing:
            self.target_lost_at = now
            return Outcome(log=f"the target's liveliness token is gone at step {t}")
        if back and not self.finishing:
            self.target_lost_at = None
            again = not truth_in  # the restarted target waits for b(t): send it again
            return Outcome(log=f"the target is back at step {t}" + (f"; broadcasting b({t}) again" if again else ""),
                           rebroadcast=again)
        return NOTHING

    def searcher_token(self, sid: int, *, alive: bool, t: int) -> Outcome:
        """Searcher ``sid``'s token came (``alive``) or went while the server is at step ``t``."""
        if sid not in self.ids:
            return Outcome(reject=f"liveliness token of unknown searcher {sid}")
        if alive and sid in self.rejoining:
            self.rejoining.discard(sid)
            self.back.add(sid)
            return Outcome(log=f"searcher {sid} joined again; it is counted from step {t + 1} on")
        if alive and sid in self.lost and not self.finishing:
            # the same process, frozen or cut off past the lease (a restarted one asks to join first): it goes
            # on from its own state, as a restarted one from its checkpoint
            self.back.add(sid)
            return Outcome(log=f"searcher {sid} is back after it was lost (its token came back: it was frozen or "
                               f"cut off); it is counted from step {t + 1} on")
        if alive:
            self.alive.add(sid)
        elif sid in self.back:
            self.back.discard(sid)
        elif sid in self.alive:
            self.alive.discard(sid)
            self.lost.add(sid)
            if not self.finishing:
                return Outcome(log=f"searcher {sid} lost (liveliness token gone) at step {max(t, 0)}")
        return NOTHING

    # ------------------------------------------------------------ joins
    def join(self, request: JoinRequest, *, t: int) -> tuple[int | None, str | None]:
        """``(id, None)`` handed to the joining role at step ``t`` (the target: 0), or ``(None, why not)``."""
        if request.role == "target":
            return (None, "a target is already in this run") if self.target_alive else (0, None)
        sid = request.id
        again = request.asker is not None and request.asker in self.askers.values()
        if sid is None and again:  # asked again (the first answer came too late): the id it was handed
            sid = next(j for j, asker in self.askers.items() if asker == request.asker)
        elif sid is None:
            free = [j for j in self.ids if j not in self.handed and j not in self.alive and j not in self.lost]
            if not free:
                return None, "no free searcher id in this run"
            sid = free[0]
        if sid not in self.ids:
            return None, f"searcher id {sid} is not in the run's config (ids {self.ids})"
        if t >= 0 and sid in self.lost and sid not in self.back:
            self.rejoining.add(sid)  # a searcher that went away joins again (restarted from its checkpoint)
        elif self.awaited is not None and sid in self.awaited and sid not in self.alive:
            pass  # a member of the step this resumed server does again, restarted too: it is waited for
        elif again and self.askers.get(sid) == request.asker:
            pass  # the same process asking again for the id it was handed: the same answer (idempotent)
        elif sid in self.handed or sid in self.alive or sid in self.lost or t >= 0:
            return None, f"searcher {sid} cannot join now (taken, lost, or the run has started)"
        self.handed.add(sid)
        if request.asker is not None:
            self.askers[sid] = request.asker
        return sid, None

    # ------------------------------------------------------------ steps
    def ready(self, expected: set[int]) -> bool:
        """The target and the ``expected`` searchers are alive: the run can start."""
        return self.target_alive and self.alive >= expected

    def start(self, expected: set[int]) -> list[int]:
        """The run starts with those of the ``expected`` searchers that are alive; the others are lost from here on
        (returned, sorted). :class:`RunError` without the target, or without any of ``expected`` (a resumed
        server whose members were all lost expects none: its run goes on, and they may join again)."""
        if not self.target_alive:
            raise RunError("no target joined within network.join_timeout_ms")
        missing = sorted(expected - self.alive)
        if expected and len(missing) == len(expected):
            raise RunError("no searcher joined within network.join_timeout_ms")
        self.lost.update(missing)
        return missing

    def next_step(self) -> None:
        """The searchers back are members from the next broadcast on."""
        self.lost -= self.back
        self.alive |= self.back
        self.back.clear()

    def in_run(self) -> list[int]:
        """The searchers in the run (a restarted one once let back): a Stop reaches each of them."""
        return sorted(self.alive | self.back | self.rejoining)

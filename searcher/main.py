"""A searcher process: decides from the belief broadcast and its neighbours' coverage, senses, reports.

A thin shell around :class:`common.model.agents.SearcherModel`, calling its methods in
the order of :mod:`common.model.sim`. Per step ``t`` (on the broadcast ``b(t)``):

1. ``t >= 1``: wait for the neighbours' final coverage of ``t - 1`` (round K),
   ``begin_step``; then for each round ``r = 0..K``: ``propose`` given the
   others' latest positions or intents; for ``r < K`` publish the intent as
   coverage ``(t, round r)`` and wait for the others' round-``r`` intents;
   ``commit`` the round-K proposal.
2. Query the target's presence answer for the coverage square, draw the noise
   (``sense``), publish the report; then publish the final coverage ``(t, round
   K)`` (the neighbours need it only at ``t + 1``: off the critical path).

With ``--checkpoint FILE`` it writes its checkpoint at the end of every step
(:mod:`common.runtime.checkpoint`: step, position, both random streams, the others' last
known positions); with ``--resume`` too, a restarted searcher joins the running
run again under its id, goes on from that checkpoint, and is counted again from
the server's next broadcast on. Its first step back takes the others' positions
from that broadcast (their earlier coverage messages went out before it was up).

With ``--record DIR``, once the report is out (off the critical path), the
searcher logs its position, track, coverage and, when it computed them this
step, its lookahead values to its part of the run's Rerun recording, flushed.

Neighbours come with the belief (protocol v2, docs/contracts.md, "Wire protocol"): its
``peers`` are the searchers whose coverage can touch this step's decision (the
server's neighbour sets, :mod:`common.model.neighbours`), its ``send_to`` those to
send this step's coverage to. A neighbour whose liveliness token is gone is not
waited for, and a message that does not arrive by the deadline is replaced by the
last known position (or the previous intent).
"""

from __future__ import annotations

import argparse
import time

from common.contract.messages import (
    Ask,
    Belief,
    Coverage,
    Report,
    SenseQuery,
    SenseReply,
    Stop,
    check_belief,
    check_coverage,
    check_key_id,
    check_sense_reply,
    check_window,
)
from common.errors import ConfigError, DecodeError
from common.model.agents import SearcherModel, geometry_of, initial_positions
from common.model.config import DEFAULTS
from common.model.neighbours import radii_of
from common.model.rng import streams
from common.net.node import Endpoint, Event, Liveliness, Request, Sample
from common.net.recovery import Asks, LossMeter, Patience, retry_gap_s
from common.runtime.args import add_endpoint_args, add_record_args
from common.runtime.checkpoint import add_checkpoint_args, restoring, write_checkpoint
from common.runtime.role import RoleProcess, role_main

SEARCHER_CHECKPOINT = {"t": int, "model": dict, "last_final": dict, "reports": dict}
KEEP_REPORTS = 2  # a restarted server may do the step before the current one again
SENSE_RETRY_S = 0.02  # without network.recover: no answer to the sense query (lost, or no target): ask again after this
# One attempt of a sense query waits at most this long: a query that the target took with it when it was
# killed times out and is asked again (a restarted target answers it from its checkpointed truth), instead
# of waiting out the whole step's deadline and losing the report.
SENSE_ATTEMPT_S = 0.5


class _Stopped(Exception):
    """The server said stop (or went away) in the middle of a step."""


class Searcher:
    def __init__(self, node: Endpoint, config: dict, searcher_id: int, *, recorder=None,
                 checkpoint: str | None = None, resume: dict | None = None):
        self.node, self.keys = node, node.keys
        self.recorder = recorder  # common.recording.Recorder or None
        self.config = config
        self.id = searcher_id
        self.ids = [s["id"] for s in config["searchers"]]
        rngs = streams(config["seed"], self.ids)
        self.model = SearcherModel(config=config, searcher_id=searcher_id,
                                   policy_rng=rngs.searcher_policy[searcher_id],
                                   sensor_rng=rngs.searcher_sensor[searcher_id])
        self.geo = geometry_of(config)
        _, self.belief_radius = radii_of(config)
        self.K = config["negotiation_rounds"]
        start = initial_positions(config)
        self.last_final = {j: (0, start[j]) for j in self.ids}  # others' last known (t, position)
        self.previous_final: dict[int, tuple[int, tuple[int, int]]] = {}  # ... and the one before it
        self.buffer: dict[tuple[int, int, int], tuple[int, int]] = {}  # (t, round, id) -> position
        self.need_seq = -1  # coverage messages ordered before this one are late
        # (t, id): final coverage of t that id was told to send here, but that no decision reads (id is not a peer
        # at t + 1: it moved out of reach); not late when it comes after the decision
        self.unneeded: set[tuple[int, int]] = set()
        self.beliefs: dict[int, Belief] = {}
        self.peers_gone: set[int] = set()  # peers whose token went (not waited for, unless it comes back)
        self.send_to: dict[int, tuple[int, ...]] = {}  # whom it sent its coverage of a recent step to, by step
        self.t = -1
        self.stop: Stop | None = None
        self.sent_reports: dict[int, Report] = {}  # the last KEEP_REPORTS steps' reports, by step
        self.sent_coverage: dict[tuple[int, int], bytes] = {}  # (t, round) -> the coverage it put, recent steps
        self.decision_s = self.decision_cpu_s = 0.0  # time in model.propose (wall, this thread's CPU)
        net = config["network"]
        self.recover, self.recover_s = net["recover"], net["recover_ms"] / 1000.0
        self.belief_patience = Patience(recover_s=self.recover_s)  # how long its beliefs usually take
        self.coverage_patience = Patience(recover_s=self.recover_s)  # ... and its neighbours' coverage
        self.sense_meter = LossMeter()  # the sense answers it had to ask for again
        self.asks: Asks | None = None  # the recovery asks of the coverage it waits for now
        self.belief_asks: Asks | None = None  # ... of the belief it waits for now (of step self.t + 1)
        self.belief_recovered = False  # the last new belief came as the answer to an ask
        self.answered_first: set[int] = set()  # steps whose belief came as an answer first: its publication is due
        self.checkpoint = checkpoint
        if resume is not None:
            with restoring(checkpoint):
                self.model.restore(resume["model"])
                self.last_final = {int(j): (t, tuple(pos)) for j, (t, *pos) in resume["last_final"].items()}
                for tr, sent in resume["reports"].items():
                    self.sent_reports[int(tr)] = Report(t=int(tr), id=searcher_id, pos=tuple(sent["pos"]),
                                                        bits=tuple(sent["bits"]))
                    self.send_to[int(tr)] = tuple(sent["send_to"])
            self.t, self.need_seq = resume["t"], self._seq(resume["t"], self.K) + 1

    def _seq(self, t: int, rnd: int) -> int:
        return t * (self.K + 1) + rnd

    # ------------------------------------------------------------ events
    def handle(self, event: Event) -> None:
        match event:
            case Sample(topic="coverage", key=key, payload=payload, recovered=recovered):
                self.on_coverage(key, payload, recovered=recovered)
            case Sample(topic="belief", payload=payload, recovered=recovered):
                self.on_belief(payload, recovered=recovered)
            case Request(topic="ask_report"):
                self.on_ask_report(event)
            case Request(topic="ask_coverage"):
                self.on_ask_coverage(event)
            case Liveliness():
                self.on_alive(event)
            case Sample(topic="stop", payload=payload):
                self.on_stop(payload)

    def on_belief(self, payload: bytes, *, recovered: bool = False) -> None:
        node = self.node
        msg = node.accept(lambda: check_belief(
            Belief.from_msgpack(payload), shape=self.geo.shape, target_mobility=self.geo.target_mobility, ids=self.ids,
            searcher_id=self.id))
        if msg is None:
            return
        if (msg.t <= self.t or msg.t in self.beliefs) and recovered:
            node.duplicate()  # the answer to an ask that the broadcast itself overtook
        elif msg.t in self.answered_first:
            self.answered_first.discard(msg.t)  # the publication that an answer overtook, not a re-sent broadcast
            self.belief_patience.came_late(msg.t)
            node.duplicate()
        elif msg.t <= self.t or msg.t in self.beliefs:
            # a re-sent broadcast gets the cached report (idempotence by (t, id)): the server missed it,
            # or a restarted server does that step again
            sent = self.sent_reports.get(msg.t)
            if sent is not None:
                node.duplicate()
                node.publish(self.keys.report(self.id), sent, channel="report")
                # and the step's final coverage: with the roles linked only through the server's router
                # (secure mode), what was sent while a restarted server was down never arrived
                self.publish_coverage(self.send_to.get(msg.t, ()), Coverage(t=msg.t, id=self.id, round=self.K,
                                                                            pos=sent.pos))
            elif msg.t < self.t:
                node.late()
            else:
                node.duplicate()
        else:
            self.beliefs[msg.t] = msg
            self.belief_recovered = recovered
            if recovered:
                node.recovered()
                self.answered_first = {t for t in self.answered_first if t > msg.t - KEEP_REPORTS} | {msg.t}

    def on_coverage(self, key: str, payload: bytes, *, recovered: bool = False) -> None:
        node = self.node
        node.received()
        try:
            key_id, to_id = self.keys.parse_coverage(key)
        except DecodeError as exc:
            node.reject(str(exc))
            return
        if key_id == self.id or to_id != self.id:  # the subscription is remote-only and this one's mailbox
            node.reject(f"coverage on the key {key!r} is not for searcher {self.id} from another searcher")
            return
        try:
            msg = Coverage.from_msgpack(payload)
            check_key_id(key_id, msg.id, "coverage")
        except DecodeError as exc:
            node.reject(str(exc))
            return
        unneeded = msg.round == self.K and (msg.t, msg.id) in self.unneeded
        if self._seq(msg.t, min(msg.round, self.K)) < self.need_seq and not unneeded:
            node.late()
            return
        try:
            check_coverage(msg, key_id=key_id, ids=self.ids, shape=self.geo.shape,
                           mobility=self.geo.searcher_mobility, rounds=self.K, last=self._final_before(msg.id, msg.t))
        except DecodeError as exc:
            node.reject(str(exc))
            return
        if unneeded:  # sent here on a guess of the server's that turned out wide: its position is news, no more
            self.unneeded.discard((msg.t, msg.id))
            self._note_final(msg.id, msg.t, msg.pos)
            return
        slot = (msg.t, msg.round, msg.id)
        if slot in self.buffer:
            node.duplicate()
            if not recovered:  # the publication, after the answer to an ask: late, not lost
                self.coverage_patience.came_late(slot)
            return
        self.buffer[slot] = msg.pos
        if msg.round == self.K:
            self._note_final(msg.id, msg.t, msg.pos)
        if recovered:
            node.recovered()
        now = time.monotonic()
        if self.asks is not None:
            self.asks.arrived(slot, now, recovered=recovered)
        if self.belief_asks is not None and msg.t > self.t and msg.id > self.id:
            # a neighbour decided step t, and the server sends b(t) in increasing ids: this one's is out
            self.belief_asks.hurry(self.t + 1, now)
        elif self.belief_asks is not None and msg.t == self.t and msg.round == self.K and all(
                (msg.t, self.K, j) in self.buffer or j in self.peers_gone for j in self.send_to.get(msg.t, ())):
            # the last neighbour's final coverage of t: it comes right after that neighbour's report, so the
            # server is about to have every report of t; the wait for b(t + 1) counts from here, not from its own
            # report (a wait that began while a neighbour was still deciding, or recovering, is not the usual one)
            self.belief_asks.restart(now)

    def _note_final(self, j: int, t: int, pos) -> None:
        """Searcher ``j``'s final coverage of ``t``: its last known position, if newer."""
        if t > self.last_final[j][0]:
            self.previous_final[j] = self.last_final[j]
            self.last_final[j] = (t, pos)

    def _final_before(self, j: int, t: int):
        """Searcher ``j``'s last known ``(step, position)`` before step ``t`` (None if not known), which its
        coverage of ``t`` must be a feasible move from: its final of ``t`` may come before an intent of ``t``
        (another route, or an ask's answer)."""
        last = self.last_final.get(j)
        if last is None or last[0] < t:
            return last
        previous = self.previous_final.get(j)
        return previous if previous is not None and previous[0] < t else None

    def on_ask_report(self, event: Request) -> None:
        """The server asks again for the report of step ``t`` (recovery): the cached one, or none yet."""
        ask = self.node.accept_ask(event)
        if ask is None:
            return
        self.node.leases.grant(event.key, ask.copies)  # the queryable is on its own report key only
        report = self.sent_reports.get(ask.t)
        if report is None:
            self.node.no_reply(event.query)
            if self.belief_asks is not None and ask.t > self.t:  # the server is at step t: b(t) is out
                self.belief_asks.hurry(self.t + 1, time.monotonic())
        else:
            self.node.reply(event.query, self.keys.report(self.id), report, channel="report")

    def on_ask_coverage(self, event: Request) -> None:
        """A neighbour asks again for the coverage ``(t, round)`` it waits for (recovery)."""
        ask = self.node.accept_ask(event)
        if ask is None:
            return
        try:
            from_id, to_id = self.keys.parse_coverage(event.key)
        except DecodeError as exc:
            self.node.reject(str(exc))
            self.node.reply_error(event.query, str(exc))
            return
        if from_id != self.id or to_id == self.id:  # not a mailbox it puts its coverage into
            self.node.no_reply(event.query)
            return
        self.node.leases.grant(event.key, ask.copies)
        payload = self.sent_coverage.get((ask.t, ask.round))
        if payload is None:
            self.node.no_reply(event.query)
        else:
            self.node.reply(event.query, event.key, payload, channel="coverage")

    def on_alive(self, event: Liveliness) -> None:
        change = self.node.member_liveliness(event)
        if change is not None and change[0] == "searcher" and change[1] != self.id:
            (self.peers_gone.discard if event.alive else self.peers_gone.add)(change[1])  # back: a restarted peer

    def on_stop(self, payload: bytes) -> None:
        stop = self.node.accept(lambda: Stop.from_msgpack(payload))
        if stop is not None:
            self.stop = stop

    def pump(self, timeout_s: float | None) -> None:
        self.node.pump(self.handle, timeout_s)
        if self.stop is not None:
            raise _Stopped()

    # ------------------------------------------------------------ the step
    def wait_coverage(self, t: int, rnd: int, peers: list[int], fallback: dict, deadline: float, *,
                      wait_for=None) -> dict:
        """The peers' coverage ``(t, rnd)``: waits until each is in (each of ``wait_for``, if given), its
        sender gone, or the deadline; a peer's ``fallback`` where its coverage is missing. With
        ``network.recover``, one that is late by the usual wait is asked for again (:mod:`common.net.recovery`)."""
        waited = peers if wait_for is None else [j for j in peers if j in wait_for]
        slots = [(t, rnd, j) for j in waited]
        if self.recover:
            for _ in range(sum(s in self.buffer for s in slots)):  # in before the wait began: a wait of 0
                self.coverage_patience.sample(0.0)
            self.asks = Asks(self.coverage_patience, [s for s in slots if s not in self.buffer], now=time.monotonic())
        try:
            while True:
                missing = [s for s in slots if s not in self.buffer and s[2] not in self.peers_gone]
                if not missing:
                    break
                now = time.monotonic()
                remaining = deadline - now
                if remaining <= 0:
                    self.node.log(f"step {t} round {rnd}: no coverage from {[s[2] for s in missing]} by the deadline")
                    break
                if self.asks is not None:
                    for _, _, j in self.asks.due(missing, now) if self.node.settled() else ():
                        ask = Ask(t=t, round=rnd, copies=self.coverage_patience.meter.copies)
                        self.node.ask(self.keys.coverage(j, self.id), ask, topic="coverage", channel="coverage")
                    wake_s = self.asks.wake_s(missing, now)
                    remaining = remaining if wake_s is None else min(remaining, wake_s)
                self.pump(remaining)
        finally:
            self.asks = None
        self.need_seq = self._seq(t, rnd) + 1
        return {j: self.buffer.get((t, rnd, j), fallback[j]) for j in peers}

    def sense(self, t: int, cells, deadline: float) -> list[int] | None:
        """The target's presence answer for ``cells`` at ``t`` (None if it never comes by the deadline).

        No reply at all means no target answers now (a restarted one is on its way), and a timeout of one
        attempt (``SENSE_ATTEMPT_S``) that the query was lost with a killed target: either way the query is
        asked again (after ``SENSE_RETRY_S``, handling events meanwhile) until the deadline. An invalid
        answer or a refusal ends it."""
        query = SenseQuery(t=t, id=self.id, pos=self.model.position, cells=tuple(cells),
                           copies=self.sense_meter.copies if self.recover else 1)
        errors: list[str] = []
        tries = 0
        while (remaining := deadline - time.monotonic()) > 0:
            if tries:
                self.node.asked_again()  # a sense query asked again is a recovery ask
            oks, errors = self.node.query(self.keys.sense, query, timeout_s=min(remaining, SENSE_ATTEMPT_S))
            for payload in oks:
                self.node.received()
                try:
                    reply = SenseReply.from_msgpack(payload)
                    check_sense_reply(reply, t=t, searcher_id=self.id, n_cells=len(cells))
                except DecodeError as exc:
                    self.node.reject(str(exc))
                    continue
                if tries:
                    self.node.recovered()
                self.sense_meter.note(lost=tries > 0)
                return list(reply.presence)
            if oks or any(e != "Timeout" for e in errors):  # an invalid answer or a refusal: asking again won't help
                break
            tries += 1  # with recovery: as an ask's
            retry_s = retry_gap_s(tries, recover_s=self.recover_s) if self.recover else SENSE_RETRY_S
            self.pump(min(retry_s, max(deadline - time.monotonic(), 0.0)))
        self.node.log(f"step {t}: no presence answer from the target ({errors[0][:80] if errors else 'no reply'})")
        return None

    def publish_coverage(self, to_ids, coverage: Coverage) -> None:
        """``coverage`` into the mailbox of each of ``to_ids`` (its neighbours), kept to answer recovery asks."""
        payload = self.sent_coverage[(coverage.t, coverage.round)] = coverage.to_msgpack()
        self.node.publish_to([self.keys.coverage(self.id, j) for j in to_ids], payload, channel="coverage")

    def propose(self, intent: dict):
        """``model.propose``, timed (``mts bench`` reports the decision time over processes)."""
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        try:
            return self.model.propose(intent)
        finally:
            self.decision_s += time.perf_counter() - wall0
            self.decision_cpu_s += time.thread_time() - cpu0

    def step(self, belief: Belief) -> bool:
        """Step ``belief.t`` (the server sends a belief only to the searchers it counts); False if the
        belief's window does not hold what the decision reads (rejected: nothing done)."""
        t, model, K = belief.t, self.model, self.K
        try:  # checked now, not on receipt: a belief may come in while the step before is still deciding
            check_window(belief, position=model.position, radius=self.belief_radius, shape=self.geo.shape)
        except DecodeError as exc:
            self.node.reject(str(exc))
            return False
        self.node.steps_begin()
        self.t = t
        deadline = time.monotonic() + belief.deadline_ms / 1000.0
        peers = [j for j, _, _ in belief.peers]
        if t > 0:
            # where a peer's final coverage of t - 1 is missing: the server's last known position (its report
            # of t - 1, the same position, unless that was lost too)
            fallback = {j: (r, c) for j, r, c in belief.peers}
            # waited for: the peers it sent its coverage of t - 1 to (the relation is symmetric: they send it
            # theirs); one that joined again sent no final coverage of t - 1, and a searcher just resumed did
            # no step t - 1 (no send_to of it)
            told = self.send_to.get(t - 1, ())
            self.unneeded = {(t - 1, j) for j in told if j not in fallback}
            prev = self.wait_coverage(t - 1, K, peers, fallback, deadline, wait_for=told)
            model.begin_step(prior=belief.prior, pi=belief.pi, others_prev=prev, origin=belief.origin)
            intent = prev
            for rnd in range(K + 1):
                mine = self.propose(intent)
                if rnd < K:
                    self.publish_coverage(peers, Coverage(t=t, id=self.id, round=rnd, pos=mine))
                    intent = self.wait_coverage(t, rnd, peers, intent, deadline)
            model.commit(mine)
        position = model.position
        cells = model.coverage()
        presence = self.sense(t, cells, deadline)
        if presence is not None:
            bits = model.sense(presence)
            report = self.sent_reports[t] = Report(t=t, id=self.id, pos=position, bits=tuple(bits))
            self.node.publish(self.keys.report(self.id), report, channel="report")
            self.sent_reports.pop(t - KEEP_REPORTS, None)
        self.send_to[t] = belief.send_to
        self.send_to.pop(t - KEEP_REPORTS, None)
        # After the report: the neighbours need it only at t + 1, and the server is waiting for the report.
        self.publish_coverage(belief.send_to, Coverage(t=t, id=self.id, round=K, pos=position))
        for slot in [s for s in self.buffer if s[0] < t - 1]:
            del self.buffer[slot]
        for sent in [s for s in self.sent_coverage if s[0] <= t - KEEP_REPORTS]:
            del self.sent_coverage[sent]
        return True

    def record(self, t: int, previous: tuple[int, int], values_before) -> None:
        """Log step ``t`` (main thread: rerun's ``set_time`` is thread-local) and flush.

        The lookahead values are logged only if this step's ``propose`` computed
        them (a new ``last_values`` array; not when inertia kept the searcher
        still or it explored), exactly as ``mts sim`` decides.
        """
        from common.recording.recorder import move_values  # lazy: rerun is loaded only when recording

        fresh = self.model.last_values if self.model.last_values is not values_before else None
        self.recorder.searcher_step(t, searcher_id=self.id, position=self.model.position,
                                    values=move_values(previous, fresh, config=self.config))
        self.recorder.flush()

    def save(self, t: int) -> None:
        """The checkpoint of the end of step ``t`` (:mod:`common.runtime.checkpoint`)."""
        write_checkpoint(self.checkpoint, {
            "role": "searcher", "id": self.id, "run_id": self.keys.run_id, "t": t, "model": self.model.state(),
            "last_final": {str(j): [tj, *pos] for j, (tj, pos) in self.last_final.items()},
            # what a re-sent broadcast of a recent step gets again (a server restarted too may redo the step)
            "reports": {str(tr): {"pos": list(r.pos), "bits": list(r.bits), "send_to": list(self.send_to.get(tr, ()))}
                        for tr, r in self.sent_reports.items()},
        })

    def wait_belief(self) -> None:
        """Until a belief is in; with ``network.recover``, one that is late by the usual wait (or whose step a
        neighbour's coverage shows is out) is asked for again (:mod:`common.net.recovery`)."""
        want = self.t + 1
        if not self.recover:
            while not self.beliefs:
                self.pump(None)
            return
        asks = self.belief_asks = Asks(self.belief_patience, [want], now=time.monotonic())
        try:
            while not self.beliefs:
                now = time.monotonic()
                if self.node.settled() and asks.due([want], now):
                    ask = Ask(t=want, copies=self.belief_patience.meter.copies)
                    self.node.ask(self.keys.belief(self.id), ask, topic="belief", channel="belief")
                self.pump(asks.wake_s([want], now))
            asks.arrived(want, time.monotonic(), recovered=self.belief_recovered)
        finally:
            self.belief_asks = None

    def run(self) -> None:
        try:
            while True:
                self.wait_belief()
                t = min(self.beliefs)
                previous, values_before = self.model.position, self.model.last_values
                stepped = self.step(self.beliefs.pop(t))
                if stepped and self.recorder is not None:
                    self.record(t, previous, values_before)
                if stepped and self.checkpoint is not None:
                    self.save(t)
                for old in [s for s in self.beliefs if s <= t]:
                    del self.beliefs[old]
        except _Stopped:
            return


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mts-searcher", description="An mts searcher process.")
    parser.add_argument("--id", type=int, default=None, help="searcher id (default: the server hands one out)")
    add_endpoint_args(parser, server=False)
    parser.add_argument("--join-timeout-ms", type=int, default=DEFAULTS["network"]["join_timeout_ms"],
                        help="how long to wait for the server at start")
    add_record_args(parser)
    add_checkpoint_args(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return role_main(f"searcher {args.id if args.id is not None else '?'}", lambda: _search(args))


def _search(args: argparse.Namespace) -> int:
    if args.resume and args.id is None:
        raise ConfigError("--resume needs --id (the searcher to resume)")
    with RoleProcess(args, role="searcher", node_id=args.id, checkpoint_fields=SEARCHER_CHECKPOINT,
                     lookahead=True) as shell:
        timeout_s = args.join_timeout_ms / 1000.0
        reply = shell.join_run(timeout_s=timeout_s)
        recorder = shell.ready(reply.config)
        node, keys = shell.node, shell.keys
        searcher = Searcher(node, reply.config, reply.id, recorder=recorder, checkpoint=args.checkpoint,
                            resume=shell.resume)
        node.subscribe(keys.belief(reply.id), "belief")
        node.subscribe(keys.coverage_inbox(reply.id), "coverage", remote_only=True)
        node.subscribe(keys.stop, "stop")
        node.queryable(keys.report(reply.id), "ask_report")
        node.queryable(keys.coverage_outbox(reply.id), "ask_coverage")
        node.watch_alive()
        # ready only once the target's presence answers are reachable (else step 0 loses its reports)
        if not node.wait_queryable(keys.sense, timeout_s=timeout_s):
            node.log("no route to the target's presence answers yet; joining anyway")
        node.declare_alive("searcher", reply.id)
        try:
            searcher.run()
        finally:
            shell.stats["lookahead_expectation"] = "monte_carlo" if searcher.model.used_monte_carlo else "exact"
            shell.stats["decision_s"], shell.stats["decision_cpu_s"] = searcher.decision_s, searcher.decision_cpu_s
    return 0

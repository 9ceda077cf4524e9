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
    Stop,
    check_belief,
    check_window,
)
from common.errors import ConfigError
from common.model.agents import SearcherModel, geometry_of, initial_positions
from common.model.config import DEFAULTS
from common.model.neighbours import radii_of
from common.model.rng import streams
from common.net.node import Endpoint, Event, Liveliness, Request, Sample
from common.net.recovery import BeliefInbox
from common.runtime.args import add_endpoint_args, add_record_args
from common.runtime.checkpoint import SearcherCheckpoint, SentReport, add_checkpoint_args, restoring, write_checkpoint
from common.runtime.logs import add_log_level_arg
from common.runtime.role import RoleProcess, role_main
from searcher.mailbox import Mailbox, Sent
from searcher.presence import Presence

KEEP_REPORTS = 2  # a restarted server may do the step before the current one again

class _Stopped(Exception):
    """The server said stop (or went away) in the middle of a step."""


class Searcher:
    def __init__(self, node: Endpoint, config: dict, searcher_id: int, *, recorder=None,
                 checkpoint: str | None = None, resume: SearcherCheckpoint | None = None):
        self.node = node
        self.recorder = recorder  # common.recording.Recorder or None
        self.config = config
        self.id = searcher_id
        ids = [s["id"] for s in config["searchers"]]
        rngs = streams(config["seed"], ids)
        self.model = SearcherModel(config=config, searcher_id=searcher_id,
                                   policy_rng=rngs.searcher_policy[searcher_id],
                                   sensor_rng=rngs.searcher_sensor[searcher_id])
        net = config["network"]
        recover_s = net["recover_ms"] / 1000.0 if net["recover"] else None  # None: no recovery asks
        self.mailbox = Mailbox(node, searcher_id=searcher_id, ids=ids, rounds=config["negotiation_rounds"],
                               geo=geometry_of(config), start=initial_positions(config), recover_s=recover_s)
        self.inbox = BeliefInbox(recover_s=recover_s, keep=KEEP_REPORTS)  # its beliefs, and the wait for them
        self.presence = Presence(node, searcher_id=searcher_id, recover_s=recover_s)  # its sense queries
        self.beliefs: dict[int, Belief] = {}
        self.sent = Sent(keep=KEEP_REPORTS)
        self.t = -1
        self.stop: Stop | None = None
        self.timing = {"decision_s": 0.0, "decision_cpu_s": 0.0}  # time in model.propose (wall, this thread's CPU)
        self.checkpoint = checkpoint
        if resume is not None:
            with restoring(checkpoint):
                self.model.restore(resume.model)
                self.mailbox.last_final = dict(resume.last_final)
                for sent in resume.reports:
                    self.sent.reports[sent.t] = Report(t=sent.t, id=searcher_id, pos=sent.pos, bits=sent.bits)
                    self.sent.send_to[sent.t] = sent.send_to
            self.t = resume.t
            self.mailbox.resume_at(resume.t)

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
                self.sent.on_ask_coverage(self.node, event, searcher_id=self.id)
            case Liveliness():
                self.on_alive(event)
            case Sample(topic="stop", payload=payload):
                self.on_stop(payload)

    def on_belief(self, payload: bytes, *, recovered: bool = False) -> None:
        node, geo = self.node, self.mailbox.geo
        msg = node.accept(lambda: check_belief(Belief.from_msgpack(payload), shape=geo.shape, ids=self.mailbox.ids,
                                               target_mobility=geo.target_mobility, searcher_id=self.id))
        if msg is None:
            return
        kind = self.inbox.take(msg.t, seen=msg.t <= self.t or msg.t in self.beliefs, recovered=recovered)
        if kind == BeliefInbox.NEW:
            self.beliefs[msg.t] = msg
            if recovered:
                node.recovered()
            return
        sent = self.sent.reports.get(msg.t) if kind == BeliefInbox.AGAIN else None
        if sent is not None:
            # a re-sent broadcast gets the cached report (idempotence by (t, id)): the server missed it,
            # or a restarted server does that step again
            node.duplicate()
            node.publish(self.node.keys.report(self.id), sent, channel="report")
            # and the step's final coverage: with the roles linked only through the server's router
            # (secure mode), what was sent while a restarted server was down never arrived
            final = Coverage(t=msg.t, id=self.id, round=self.mailbox.K, pos=sent.pos)
            self.publish_coverage(self.sent.send_to.get(msg.t, ()), final)
        elif kind == BeliefInbox.AGAIN and msg.t < self.t:
            node.late()
        else:
            node.duplicate()

    def on_coverage(self, key: str, payload: bytes, *, recovered: bool = False) -> None:
        msg = self.mailbox.take(key, payload, recovered=recovered)
        if msg is None or self.inbox.wait is None:
            return
        if msg.t > self.t and msg.id > self.id:
            # a neighbour decided step t, and the server sends b(t) in increasing ids: this one's is out
            self.inbox.hurry(self.t + 1, time.monotonic())
        elif msg.t == self.t and self.mailbox.finals_in(msg, self.sent.send_to.get(msg.t, ())):
            # the last neighbour's final coverage of t: it comes right after that neighbour's report, so the
            # server is about to have every report of t; the wait for b(t + 1) counts from here, not from its own
            # report (a wait that began while a neighbour was still deciding, or recovering, is not the usual one)
            self.inbox.restart(time.monotonic())

    def on_ask_report(self, event: Request) -> None:
        """The server asks again for the report of step ``t`` (recovery): the cached one, or none yet."""
        ask = self.node.accept_ask(event)
        if ask is None:
            return
        self.node.leases.grant(event.key, ask.copies)  # the queryable is on its own report key only
        report = self.sent.reports.get(ask.t)
        if report is None:
            self.node.no_reply(event.query)
            if ask.t > self.t:  # the server is at step t: b(t) is out
                self.inbox.hurry(self.t + 1, time.monotonic())
        else:
            self.node.reply(event.query, self.node.keys.report(self.id), report, channel="report")

    def on_alive(self, event: Liveliness) -> None:
        change = self.node.member_liveliness(event)
        if change is not None and change[0] == "searcher" and change[1] != self.id:
            gone = self.mailbox.gone
            (gone.discard if event.alive else gone.add)(change[1])  # back: a restarted peer

    def on_stop(self, payload: bytes) -> None:
        stop = self.node.accept(lambda: Stop.from_msgpack(payload))
        if stop is not None:
            self.stop = stop

    def pump(self, timeout_s: float | None) -> None:
        self.node.pump(self.handle, timeout_s)
        if self.stop is not None:
            raise _Stopped()

    # ------------------------------------------------------------ the step
    def publish_coverage(self, to_ids, coverage: Coverage) -> None:
        """``coverage`` into the mailbox of each of ``to_ids`` (its neighbours), kept to answer recovery asks."""
        payload = self.sent.coverage_of(coverage)
        self.node.publish_to([self.node.keys.coverage(self.id, j) for j in to_ids], payload, channel="coverage")

    def propose(self, intent: dict):
        """``model.propose``, timed (``mts bench`` reports the decision time over processes)."""
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        try:
            move = self.model.propose(intent)
            if self.model.refusal is not None:  # its policy's move is not feasible: it stays (docs/policies.md)
                self.node.reject(self.model.refusal)
            return move
        finally:
            self.timing["decision_s"] += time.perf_counter() - wall0
            self.timing["decision_cpu_s"] += time.thread_time() - cpu0

    def decide(self, belief: Belief, deadline: float) -> None:
        """Steps 1 of the module's list for ``t >= 1``: the neighbours' final coverage of ``t - 1``, then the
        negotiation rounds, and the commit."""
        t, model, K, mailbox = belief.t, self.model, self.mailbox.K, self.mailbox
        peers = [j for j, _, _ in belief.peers]
        # where a peer's final coverage of t - 1 is missing: the server's last known position (its report
        # of t - 1, the same position, unless that was lost too)
        fallback = {j: (r, c) for j, r, c in belief.peers}
        # waited for: the peers it sent its coverage of t - 1 to (the relation is symmetric: they send it
        # theirs); one that joined again sent no final coverage of t - 1, and a searcher just resumed did
        # no step t - 1 (no send_to of it)
        told = self.sent.send_to.get(t - 1, ())
        mailbox.unneeded = {(t - 1, j) for j in told if j not in fallback}
        prev = mailbox.wait_round(t - 1, K, peers, fallback, deadline, pump=self.pump, wait_for=told)
        model.begin_step(prior=belief.prior, pi=belief.pi, others_prev=prev, origin=belief.origin)
        intent = prev
        for rnd in range(K + 1):
            mine = self.propose(intent)
            if rnd < K:
                self.publish_coverage(peers, Coverage(t=t, id=self.id, round=rnd, pos=mine))
                intent = mailbox.wait_round(t, rnd, peers, intent, deadline, pump=self.pump)
        model.commit(mine)

    def step(self, belief: Belief) -> bool:
        """Step ``belief.t`` (the server sends a belief only to the searchers it counts); False if the
        belief's window does not hold what the decision reads (rejected: nothing done)."""
        t, model = belief.t, self.model
        # checked now, not on receipt: a belief may come in while the step before is still deciding
        if not self.node.valid(lambda: check_window(belief, position=model.position,
                                                    radius=radii_of(self.config)[1], shape=self.mailbox.geo.shape)):
            return False
        self.node.steps_begin()
        self.t = t
        deadline = time.monotonic() + belief.deadline_ms / 1000.0
        if t > 0:
            self.decide(belief, deadline)
        position = model.position
        cells = model.coverage()
        presence = self.presence.ask(t, position, cells, deadline, pump=self.pump)
        if presence is not None:
            bits = model.sense(presence)
            report = Report(t=t, id=self.id, pos=position, bits=tuple(bits))
            self.sent.report(report)
            self.node.publish(self.node.keys.report(self.id), report, channel="report")
        self.sent.step_done(t, belief.send_to)
        # After the report: the neighbours need it only at t + 1, and the server is waiting for the report.
        self.publish_coverage(belief.send_to, Coverage(t=t, id=self.id, round=self.mailbox.K, pos=position))
        self.mailbox.forget_before(t - 1)
        self.sent.forget_coverage(t)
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
        write_checkpoint(self.checkpoint, SearcherCheckpoint(
            run_id=self.node.keys.run_id, id=self.id, t=t, model=self.model.state(),
            last_final=dict(self.mailbox.last_final),
            # what a re-sent broadcast of a recent step gets again (a server restarted too may redo the step)
            reports=tuple(SentReport(t=tr, pos=r.pos, bits=r.bits, send_to=tuple(self.sent.send_to.get(tr, ())))
                          for tr, r in self.sent.reports.items()),
        ))

    def wait_belief(self) -> None:
        """Until a belief is in; with recovery, one that is late by the usual wait (or whose step a neighbour's
        coverage shows is out) is asked for again (:mod:`common.net.recovery`)."""
        def ask(t: int, copies: int) -> None:
            self.node.ask(self.node.keys.belief(self.id), Ask(t=t, copies=copies), topic="belief", channel="belief")

        self.inbox.wait_for(self.t + 1, here=lambda: bool(self.beliefs), ask=ask, pump=self.pump,
                            clock=time.monotonic, settled=self.node.settled)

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
    add_log_level_arg(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return role_main(f"searcher {args.id if args.id is not None else '?'}", lambda: _search(args),
                     log_level=args.log_level)


def _search(args: argparse.Namespace) -> int:
    if args.resume and args.id is None:
        raise ConfigError("--resume needs --id (the searcher to resume)")
    with RoleProcess(args, role="searcher", node_id=args.id, checkpoint=SearcherCheckpoint, lookahead=True) as shell:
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
        if not node.wait_queryable(keys.sense(reply.id), timeout_s=timeout_s):
            node.log("no route to the target's presence answers yet; joining anyway")
        node.declare_alive("searcher", reply.id)
        try:
            searcher.run()
        finally:
            shell.stats["lookahead_expectation"] = "monte_carlo" if searcher.model.used_monte_carlo else "exact"
            shell.stats.update(searcher.timing)
    return 0

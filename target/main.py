"""The target process: owns the true position, moves by its policy, answers presence.

A thin shell around :class:`common.model.agents.TargetModel`. On its message of ``b(t)``
(``server/belief/target``; ``t >= 1``) it moves exactly as :mod:`common.model.sim` does, with what its
policy reads carried by that message (the whole prior for the learned target, the searchers' positions
of ``t - 1`` for ``max_distance``); then it publishes
its true position (for the server's trace only) and answers the sense queries
of ``t``. A query that arrives before the move for its step waits; a repeated
query gets the cached answer (idempotence by ``(t, id)``). With ``--record
DIR``, once the step's queries are answered, it logs the true position to its
part of the run's Rerun recording, flushed.

With ``--checkpoint FILE`` it writes its checkpoint once it has moved, before
its truth goes out (so the server never holds a truth that a restarted target
would draw again); with ``--resume`` it joins again as the run's target and goes
on from it: the same position, random stream and recent true positions.
"""

from __future__ import annotations

import argparse
import time

from common.contract.messages import (
    Ask,
    SenseQuery,
    SenseReply,
    Stop,
    TargetBelief,
    Truth,
    check_sense_query,
    check_target_belief,
)
from common.model.agents import TargetModel, geometry_of, initial_positions
from common.model.config import DEFAULTS
from common.model.rng import streams
from common.net.node import Endpoint, Event, Liveliness, Request, Sample
from common.net.recovery import BeliefInbox
from common.runtime.args import add_endpoint_args, add_record_args
from common.runtime.checkpoint import TargetCheckpoint, add_checkpoint_args, restoring, write_checkpoint
from common.runtime.logs import add_log_level_arg
from common.runtime.role import RoleProcess, role_main
from common.runtime.tables import target_value

KEEP_STEPS = 4  # answers kept for repeated queries


class Target:
    def __init__(self, node: Endpoint, config: dict, *, recorder=None, checkpoint: str | None = None,
                 resume: TargetCheckpoint | None = None):
        self.node, self.keys = node, node.keys
        self.recorder = recorder  # common.recording.Recorder or None
        self.config = config
        self.ids = [s["id"] for s in config["searchers"]]
        self.geo = geometry_of(config)
        rngs = streams(config["seed"], self.ids)
        value = target_value(config, quiet=True) if config["target_policy"] == "learned" else None
        self.model = TargetModel(config=config, start_rng=rngs.target_start, policy_rng=rngs.target_policy,
                                 value=value)
        self.t = -1
        self.pending: list[tuple[object, SenseQuery]] = []
        self.answers: dict[tuple[int, int], tuple[tuple, tuple[int, ...]]] = {}  # (t, id) -> (cells, presence)
        self.sensed = {j: (0, pos) for j, pos in initial_positions(config).items()}  # last answered (t, pos) by id
        self.stop: Stop | None = None
        self.positions: dict[int, tuple[int, int]] = {}  # the last KEEP_STEPS steps' true positions
        self.checkpoint = checkpoint
        net = config["network"]
        self.inbox = BeliefInbox(recover_s=net["recover_ms"] / 1000.0 if net["recover"] else None, keep=KEEP_STEPS)
        if resume is not None:
            with restoring(checkpoint):
                self.model.restore(resume.model)
            self.positions = dict(resume.positions)
            self.t = resume.t
            if recorder is not None:  # the killed process may not have logged it yet (then it is there twice)
                self.record(self.t)

    def handle(self, event: Event) -> None:
        match event:
            case Sample(topic="belief", payload=payload, recovered=recovered):
                self.on_belief(payload, recovered=recovered)
            case Request(topic="sense"):
                self.on_sense(event)
            case Liveliness():
                self.node.member_liveliness(event)
            case Sample(topic="stop", payload=payload):
                stop = self.node.accept(lambda: Stop.from_msgpack(payload))
                if stop is not None:
                    self.stop = stop

    def on_belief(self, payload: bytes, *, recovered: bool = False) -> None:
        node = self.node
        msg = node.accept(lambda: check_target_belief(
            TargetBelief.from_msgpack(payload), shape=self.geo.shape, ids=self.ids,
            needs_prior="prior" in self.model.reads))
        if msg is None:
            return
        kind = self.inbox.take(msg.t, seen=msg.t <= self.t, recovered=recovered)
        if kind == BeliefInbox.DUPLICATE:
            node.duplicate()
            return
        if kind == BeliefInbox.AGAIN:  # a re-sent broadcast: the server missed our truth, or a restarted one does
            position = self.positions.get(msg.t)  # that step again
            if position is None:
                node.late()
                return
            node.duplicate()
            node.publish(self.keys.truth, Truth(t=msg.t, pos=position))
            return
        if recovered:
            node.recovered()
        node.steps_begin()
        if msg.t > 0:
            self.model.move(prior=msg.prior, searchers_prev=[(r, c) for _, r, c in msg.positions])
            if self.model.refusal is not None:  # its policy's move is not feasible: it stays (docs/policies.md)
                node.reject(self.model.refusal)
        self.t = msg.t
        self.positions[msg.t] = self.model.position
        self.positions.pop(msg.t - KEEP_STEPS, None)
        if self.checkpoint is not None:  # before the truth goes out: a truth the server has is never redone
            self.save()
        node.publish(self.keys.truth, Truth(t=msg.t, pos=self.model.position))
        for old in [k for k in self.answers if k[0] <= self.t - KEEP_STEPS]:
            del self.answers[old]
        waiting, self.pending = self.pending, []
        for query, request in waiting:
            self.answer(query, request)
        if self.recorder is not None:  # main thread (rerun's set_time is thread-local), after the answers
            self.record(msg.t)

    def record(self, t: int) -> None:
        """Log the true position of step ``t`` to this process's part of the recording, flushed."""
        self.recorder.target_step(t, position=self.positions[t])
        self.recorder.flush()

    def save(self) -> None:
        """The checkpoint of step ``t`` (:mod:`common.runtime.checkpoint`): moved, truth not yet sent."""
        write_checkpoint(self.checkpoint, TargetCheckpoint(run_id=self.keys.run_id, t=self.t, model=self.model.state(),
                                                           positions=dict(self.positions)))

    def on_sense(self, event: Request) -> None:
        request = self.node.accept(lambda: self._sense_query(event.payload, event.key), query=event.query)
        if request is not None:
            self.answer(event.query, request)

    def _sense_query(self, payload: bytes, key: str) -> SenseQuery:
        request = SenseQuery.from_msgpack(payload)
        check_sense_query(request, key_id=self.keys.parse_sense(key), ids=self.ids, shape=self.geo.shape,
                          radius=self.geo.sensing_radius, mobility=self.geo.searcher_mobility,
                          last=self.sensed.get(request.id), target_t=self.t)
        return request

    def answer(self, query, request: SenseQuery) -> None:
        node = self.node
        if request.t > self.t:
            self.pending.append((query, request))  # answered right after the move for its step
            self.inbox.hurry(self.t + 1, time.monotonic())  # a searcher has b(t): it is out
            return
        cached = self.answers.get((request.t, request.id))
        if cached is not None and cached[0] == request.cells:
            node.duplicate()
            presence = cached[1]
        elif cached is not None:  # a second square for one step: one searcher is at one position
            node.reject(f"sense: searcher {request.id} asked about a second square at step {request.t}")
            node.reply_error(query, f"searcher {request.id} sensed another square at step {request.t}")
            return
        elif request.t == self.t:
            presence = tuple(self.model.presence(request.cells))
            self.answers[(request.t, request.id)] = (request.cells, presence)
            self.sensed[request.id] = (request.t, request.pos)
        else:
            node.late()
            node.reply_error(query, f"step {request.t} is over (the target is at step {self.t})")
            return
        node.reply(query, self.keys.sense(request.id), SenseReply(t=request.t, id=request.id, presence=presence),
                   channel="sense", copies=request.copies)

    def run(self) -> None:
        """Until the stop. With recovery a belief that is late by the usual wait (or whose step a searcher's
        sense query shows is out) is asked for again (:mod:`common.net.recovery`)."""
        def ask(t: int, copies: int) -> None:
            self.node.ask(self.keys.target_belief, Ask(t=t, copies=copies), topic="belief", channel="belief")

        def pump(timeout_s: float | None) -> None:
            self.node.pump(self.handle, timeout_s)

        while self.stop is None:
            want = self.t + 1
            self.inbox.wait_for(want, here=lambda want=want: self.stop is not None or self.t >= want, ask=ask, pump=pump,
                                clock=time.monotonic, settled=self.node.settled)
        for query, _ in self.pending:
            self.node.reply_error(query, "the run is over")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mts-target", description="The mts target (adversary) process.")
    add_endpoint_args(parser, server=False)
    parser.add_argument("--join-timeout-ms", type=int, default=DEFAULTS["network"]["join_timeout_ms"],
                        help="how long to wait for the server at start")
    add_record_args(parser)
    add_checkpoint_args(parser)
    add_log_level_arg(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return role_main("target", lambda: _play(args), log_level=args.log_level)


def _play(args: argparse.Namespace) -> int:
    with RoleProcess(args, role="target", checkpoint=TargetCheckpoint, lookahead=False) as shell:
        reply = shell.join_run(timeout_s=args.join_timeout_ms / 1000.0)
        recorder = shell.ready(reply.config)
        node, keys = shell.node, shell.keys
        target = Target(node, reply.config, recorder=recorder, checkpoint=args.checkpoint, resume=shell.resume)
        node.subscribe(keys.target_belief, "belief")
        node.subscribe(keys.stop, "stop")
        node.queryable(keys.sense_all, "sense")
        node.watch_alive()
        node.declare_alive("target")
        target.run()
    return 0

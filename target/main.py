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
from common.errors import DecodeError
from common.model.agents import TargetModel, geometry_of, initial_positions
from common.model.config import DEFAULTS
from common.model.rng import streams
from common.net.node import Endpoint, Event, Liveliness, Request, Sample
from common.net.recovery import Asks, Patience
from common.runtime.args import add_endpoint_args, add_record_args
from common.runtime.checkpoint import add_checkpoint_args, restoring, write_checkpoint
from common.runtime.role import RoleProcess, role_main
from common.runtime.tables import target_value

TARGET_CHECKPOINT = {"t": int, "model": dict, "positions": dict}
KEEP_STEPS = 4  # answers kept for repeated queries


class Target:
    def __init__(self, node: Endpoint, config: dict, *, recorder=None, checkpoint: str | None = None,
                 resume: dict | None = None):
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
        self.recover = config["network"]["recover"]
        self.belief_patience = Patience(recover_s=config["network"]["recover_ms"] / 1000.0)
        self.belief_asks: Asks | None = None  # the recovery asks of the belief it waits for (of step t + 1)
        self.belief_recovered = False  # the last new belief came as the answer to an ask
        self.answered_first: set[int] = set()  # steps whose belief came as an answer first: its publication is due
        if resume is not None:
            with restoring(checkpoint):
                self.model.restore(resume["model"])
                self.positions = {int(t): tuple(pos) for t, pos in resume["positions"].items()}
                if resume["t"] not in self.positions:
                    raise KeyError(f"no position of its own step {resume['t']}")
            self.t = resume["t"]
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
            needs_prior=self.model.policy == "learned"))
        if msg is None:
            return
        if msg.t <= self.t and recovered:  # the answer to an ask that the broadcast itself overtook
            node.duplicate()
            return
        if msg.t in self.answered_first:  # the publication that an answer overtook, not a re-sent broadcast
            self.answered_first.discard(msg.t)
            self.belief_patience.came_late(msg.t)
            node.duplicate()
            return
        if msg.t <= self.t:  # a re-sent broadcast: the server missed our truth, or a restarted one does
            position = self.positions.get(msg.t)  # that step again
            if position is None:
                node.late()
                return
            node.duplicate()
            node.publish(self.keys.truth, Truth(t=msg.t, pos=position))
            return
        self.belief_recovered = recovered
        if recovered:
            node.recovered()
            self.answered_first = {t for t in self.answered_first if t > msg.t - KEEP_STEPS} | {msg.t}
        node.steps_begin()
        if msg.t > 0:
            self.model.move(prior=msg.prior, searchers_prev=[(r, c) for _, r, c in msg.positions])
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
        write_checkpoint(self.checkpoint, {
            "role": "target", "id": None, "run_id": self.keys.run_id, "t": self.t, "model": self.model.state(),
            "positions": {str(t): list(pos) for t, pos in self.positions.items()},
        })

    def on_sense(self, event: Request) -> None:
        node, query = self.node, event.query
        node.received()
        try:
            request = SenseQuery.from_msgpack(event.payload)
            check_sense_query(request, key_id=self.keys.parse_sense(event.key), ids=self.ids, shape=self.geo.shape,
                              radius=self.geo.sensing_radius, mobility=self.geo.searcher_mobility,
                              last=self.sensed.get(request.id), target_t=self.t)
        except DecodeError as exc:
            node.reject(str(exc))
            node.reply_error(query, str(exc))
            return
        self.answer(query, request)

    def answer(self, query, request: SenseQuery) -> None:
        node = self.node
        if request.t > self.t:
            self.pending.append((query, request))  # answered right after the move for its step
            if self.belief_asks is not None:  # a searcher has b(t): it is out
                self.belief_asks.hurry(self.t + 1, time.monotonic())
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
        """Until the stop. With ``network.recover`` a belief that is late by the usual wait (or whose step a
        searcher's sense query shows is out) is asked for again (:mod:`common.net.recovery`)."""
        while self.stop is None:
            if not self.recover:
                self.node.pump(self.handle, None)
                continue
            want = self.t + 1
            asks = self.belief_asks = Asks(self.belief_patience, [want], now=time.monotonic())
            while self.stop is None and self.t < want:
                now = time.monotonic()
                if self.node.settled() and asks.due([want], now):
                    ask = Ask(t=want, copies=self.belief_patience.meter.copies)
                    self.node.ask(self.keys.target_belief, ask, topic="belief", channel="belief")
                self.node.pump(self.handle, asks.wake_s([want], now))
            asks.arrived(want, time.monotonic(), recovered=self.belief_recovered)
        self.belief_asks = None
        for query, _ in self.pending:
            self.node.reply_error(query, "the run is over")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mts-target", description="The mts target (adversary) process.")
    add_endpoint_args(parser, server=False)
    parser.add_argument("--join-timeout-ms", type=int, default=DEFAULTS["network"]["join_timeout_ms"],
                        help="how long to wait for the server at start")
    add_record_args(parser)
    add_checkpoint_args(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return role_main("target", lambda: _play(args))


def _play(args: argparse.Namespace) -> int:
    with RoleProcess(args, role="target", checkpoint_fields=TARGET_CHECKPOINT, lookahead=False) as shell:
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

"""The server process: membership by liveliness, the step loop, fusion, prediction, detection, trace.

A thin shell around :class:`common.model.agents.ServerModel`. It is the zenoh router
of the run. Per step ``t``: send ``b(t)`` (protocol v2, :meth:`Server.broadcast`: each
member searcher its window of the belief and its neighbours, the target what its
policy reads), collect the reports of the live members for
``t`` until all are in or the deadline passes (a member whose liveliness token
goes is no longer waited for), collect the target's truth, then call
``ServerModel.step`` exactly as :mod:`common.model.sim` does (reports in id order; a
missing report is missing evidence, ``obs: null``, at the last known position),
send ``b(t+1)`` and only then write the trace line (and, with ``--record
DIR``, log the step to its part of the run's Rerun recording, flushed), so the
searchers decide while the line is serialised and the step logged.

With ``--checkpoint FILE`` the server writes its checkpoint after each step's
trace line (:mod:`common.runtime.checkpoint`: the beliefs, the members, the last known
positions, the trace's size), before its status line, so "status t" means step
``t`` is on disk. Restarted with ``--resume`` it listens on the same endpoint,
cuts the trace back to the checkpoint's size, waits for the members to be seen
again and broadcasts the next step again. Its peers keep their last reports and
truths, so a re-sent broadcast gets the same answers: the trace of a run whose
server was killed and restarted is byte-identical to an uninterrupted one's, as
long as the members waited (``--wait-server-s``). A server killed after its trace's
end record (while it was telling the members to stop) finds the run over when it
resumes: it keeps the trace, publishes Stop again and exits 0.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from common.contract.messages import (
    Ask,
    Belief,
    JoinReply,
    JoinRequest,
    Report,
    Stop,
    TargetBelief,
    Truth,
    check_key_id,
    check_report,
    check_truth,
)
from common.contract.rundir import new_run_dir, write_json
from common.contract.trace import TraceWriter, read_trace
from common.errors import ConfigError, DecodeError, RunError
from common.model.agents import ServerModel, geometry_of, initial_positions
from common.model.geometry import window
from common.model.neighbours import neighbour_sets_at, radii_of
from common.model.records import end_record, header_record
from common.model.target_learning import TargetValue
from common.net.node import Endpoint, Event, Liveliness, Request, Sample
from common.net.recovery import Asks, Patience
from common.net.session import DEFAULT_ENDPOINT, listen_locators, secure_args
from common.runtime.args import add_config_args, add_endpoint_args, add_record_args, resolve_config
from common.runtime.checkpoint import add_checkpoint_args, config_hash, restoring, write_checkpoint
from common.runtime.role import RoleProcess, role_main
from common.runtime.tables import target_value

SERVER_CHECKPOINT = {"t": int, "model": dict, "last": dict, "truth_last": list, "members": list, "lost": list,
                     "trace_bytes": int, "wall_s": float, "config_hash": str}
# A live target's truth missing: the step is broadcast again, at least MAX_RESENDS times and for at least
# TARGET_SILENT_S (a short deadline under loss without recovery must not take a silent spell for a broken target)
MAX_RESENDS = 5
TARGET_SILENT_S = 10.0
STOP_WAIT_S = 5.0


class Server:
    def __init__(self, node: Endpoint, config: dict, value: TargetValue, out: Path, *, status: bool,
                 recorder=None, checkpoint: str | None = None, resume: dict | None = None,
                 wait_target_s: float = 0.0):
        self.node, self.keys = node, node.keys
        self.recorder = recorder  # common.recording.Recorder or None
        self.config = config
        self.value = value
        self.out = out
        self.status = status
        self.model = ServerModel(config=config, value=value)
        self.geo = geometry_of(config)
        self.ids = [s["id"] for s in config["searchers"]]
        self.sensors = {s["id"]: (s["pd"], s["pf"]) for s in config["searchers"]}
        self.deadline_s = config["network"]["deadline_ms"] / 1000.0
        self.recover = config["network"]["recover"]  # ask the members for their missing reports
        self.report_patience = Patience(recover_s=config["network"]["recover_ms"] / 1000.0)
        self.asks: Asks | None = None  # the recovery asks of the reports of step asks_step
        # ... and of the target's truth: its belief is sent again, which the target answers with its truth
        self.truth_patience = Patience(recover_s=config["network"]["recover_ms"] / 1000.0)
        self.truth_asks: Asks | None = None
        self.asks_step = -1
        self.beliefs_sent: dict[int | None, tuple[int, bytes]] = {}  # the last broadcast, by member (None: target)
        self.decision_radius, self.belief_radius = radii_of(config)
        self.alive: set[int] = set()
        self.lost: set[int] = set()
        self.handed: set[int] = set()
        self.askers: dict[int, str] = {}  # searcher id -> the asker token of the process it was handed to
        self.rejoining: set[int] = set()  # lost searchers the server let join again (a restarted process)
        self.back: set[int] = set()  # ... whose token is back: counted again from the next broadcast
        self.target_alive = False
        self.target_lost_at: float | None = None
        self.wait_target_s = wait_target_s  # how long a lost target may take to come back (a restarted one)
        start = initial_positions(config)
        self.last = {sid: (0, start[sid]) for sid in self.ids}  # last known (t, position)
        self.truth_last = None
        self.t = -1
        self.reports: dict[int, Report] = {}
        self.truth: Truth | None = None
        self.finishing = False
        self.checkpoint, self.resume = checkpoint, resume
        self.awaited: set[int] = set()
        if resume is not None:
            with restoring(checkpoint):
                self.model.restore(resume["model"])
                self.last = {int(j): (tj, tuple(pos)) for j, (tj, *pos) in resume["last"].items()}
                self.truth_last = (resume["truth_last"][0], tuple(resume["truth_last"][1:]))
                self.lost = {int(j) for j in resume["lost"]}
            # the step it does again: reports and the truth of it that come in while it waits for the members
            # (sent once the router was back, before the broadcast is sent again) are taken, not refused
            self.t = resume["t"] + 1
            self.awaited = set(resume["members"])  # the members it waits for before it goes on

    # ------------------------------------------------------------ events
    def handle(self, event: Event) -> None:
        match event:
            case Sample(topic="report", key=key, payload=payload, recovered=recovered):
                self.on_report(key, payload, recovered=recovered)
            case Sample(topic="truth", payload=payload):
                self.on_truth(payload)
            case Liveliness():
                self.on_alive(event)
            case Request(topic="join"):
                self.on_join(event)
            case Request(topic="ask_belief"):
                self.on_ask_belief(event)

    def on_report(self, key: str, payload: bytes, *, recovered: bool = False) -> None:
        node = self.node
        node.received()
        try:
            key_id = self.keys.searcher_id(key)
            msg = Report.from_msgpack(payload)
            check_key_id(key_id, msg.id, "report")
        except DecodeError as exc:
            node.reject(str(exc))
            return
        if not recovered:  # the publication: if after the answer to an ask, late, not lost
            self.report_patience.came_late((msg.t, msg.id))
        if msg.t < self.t or (msg.id in self.lost and msg.id in self.ids):
            node.late()
            return
        if msg.t > self.t:
            node.reject(f"report of searcher {msg.id} for step {msg.t}, the run is at step {self.t}")
            return
        try:
            check_report(msg, key_id=key_id, ids=self.ids, shape=self.geo.shape, radius=self.geo.sensing_radius,
                         mobility=self.geo.searcher_mobility, last=self.last.get(msg.id))
        except DecodeError as exc:
            node.reject(str(exc))
            return
        if msg.id in self.reports:
            node.duplicate()
            return
        self.reports[msg.id] = msg
        if recovered:
            node.recovered()
        if self.asks is not None:
            self.asks.arrived((msg.t, msg.id), time.monotonic(), recovered=recovered)

    def on_ask_belief(self, event: Request) -> None:
        """A member asks again for its message of ``b(t)`` (recovery): the last one sent to it, if it is of
        step ``t`` or later; no answer while there is none (the server is still collecting ``t - 1``)."""
        node = self.node
        ask = node.accept_ask(event)
        if ask is None:
            return
        try:
            who = self.keys.parse_belief(event.key)
        except DecodeError as exc:
            node.reject(str(exc))
            node.reply_error(event.query, str(exc))
            return
        if who is None or who in self.ids:  # a key it publishes on (a lease on any other would never be used)
            node.leases.grant(event.key, ask.copies)
        sent = self.beliefs_sent.get(who)
        if sent is None or sent[0] < ask.t:
            node.no_reply(event.query)
            return
        node.reply(event.query, event.key, sent[1], channel="belief")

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
        try:
            check_truth(msg, shape=self.geo.shape, mobility=self.geo.target_mobility, last=self.truth_last)
        except DecodeError as exc:
            node.reject(str(exc))
            return
        if self.truth is not None:
            node.duplicate()
            return
        self.truth = msg
        if self.truth_asks is not None:
            asked = "truth" in self.truth_asks.asked  # then it came for the belief sent again: not a sample
            if asked:
                node.recovered()
            self.truth_asks.arrived("truth", time.monotonic(), recovered=asked)

    def on_alive(self, event: Liveliness) -> None:
        change = self.node.liveliness(event)
        if change is None:
            return
        role, node_id, alive = *change, event.alive
        if role == "target":
            back = alive and not self.target_alive and self.target_lost_at is not None
            self.target_alive = alive
            if not alive and self.t >= 0 and not self.finishing:
                self.target_lost_at = time.monotonic()
                self.node.log(f"the target's liveliness token is gone at step {self.t}")
            elif back and not self.finishing:
                self.target_lost_at = None
                again = self.truth is None  # the restarted target waits for b(t): send it again
                self.node.log(f"the target is back at step {self.t}" + (f"; broadcasting b({self.t}) again" if again
                                                                        else ""))
                if again:
                    self.broadcast(self.t)
        elif role == "searcher":
            if node_id not in self.ids:
                self.node.reject(f"liveliness token of unknown searcher {node_id}")
            elif alive and node_id in self.rejoining:
                self.rejoining.discard(node_id)
                self.back.add(node_id)
                self.node.log(f"searcher {node_id} joined again; it is counted from step {self.t + 1} on")
            elif alive and node_id in self.lost and not self.finishing:
                # the same process, frozen or cut off past the lease (a restarted one asks to join first): it goes
                # on from its own state, as a restarted one from its checkpoint
                self.back.add(node_id)
                self.node.log(f"searcher {node_id} is back after it was lost (its token came back: it was frozen or "
                              f"cut off); it is counted from step {self.t + 1} on")
            elif alive:
                self.alive.add(node_id)
            elif node_id in self.back:
                self.back.discard(node_id)
            elif node_id in self.alive:
                self.alive.discard(node_id)
                self.lost.add(node_id)
                if not self.finishing:
                    self.node.log(f"searcher {node_id} lost (liveliness token gone) at step {max(self.t, 0)}")

    def on_join(self, event: Request) -> None:
        node, query = self.node, event.query
        node.received()
        try:
            request = JoinRequest.from_msgpack(event.payload)
        except DecodeError as exc:
            node.reject(str(exc))
            node.reply_error(query, str(exc))
            return
        if request.role == "target":
            if self.target_alive:
                node.reply_error(query, "a target is already in this run")
                return
            node.reply(query, self.keys.join, JoinReply(role="target", id=0, config=self.config, pd=None, pf=None))
            return
        sid = request.id
        again = request.asker is not None and request.asker in self.askers.values()
        if sid is None and again:  # asked again (the first answer came too late): the id it was handed
            sid = next(j for j, asker in self.askers.items() if asker == request.asker)
        elif sid is None:
            free = [j for j in self.ids if j not in self.handed and j not in self.alive and j not in self.lost]
            if not free:
                node.reply_error(query, "no free searcher id in this run")
                return
            sid = free[0]
        if sid not in self.ids:
            node.reply_error(query, f"searcher id {sid} is not in the run's config (ids {self.ids})")
            return
        if self.t >= 0 and sid in self.lost and sid not in self.back:
            self.rejoining.add(sid)  # a searcher that went away joins again (restarted from its checkpoint)
        elif self.resume is not None and sid in self.awaited and sid not in self.alive:
            pass  # a member of the step this resumed server does again, restarted too: it is waited for
        elif again and self.askers.get(sid) == request.asker:
            pass  # the same process asking again for the id it was handed: the same answer (idempotent)
        elif sid in self.handed or sid in self.alive or sid in self.lost or self.t >= 0:
            node.reply_error(query, f"searcher {sid} cannot join now (taken, lost, or the run has started)")
            return
        self.handed.add(sid)
        if request.asker is not None:
            self.askers[sid] = request.asker
        pd, pf = self.sensors[sid]
        node.reply(query, self.keys.join, JoinReply(role="searcher", id=sid, config=self.config, pd=pd, pf=pf))

    # ------------------------------------------------------------ the run
    def wait_for_members(self, expected: set[int]) -> None:
        """Until the ``expected`` searchers and the target are alive, or ``join_timeout_ms`` passes."""
        give_up = time.monotonic() + self.config["network"]["join_timeout_ms"] / 1000.0
        while not (self.target_alive and self.alive >= expected):
            remaining = give_up - time.monotonic()
            if remaining <= 0:
                break
            self.node.pump(self.handle, remaining)
        if not self.target_alive:
            raise RunError("no target joined within network.join_timeout_ms")
        missing = sorted(expected - self.alive)
        if len(missing) == len(expected):
            raise RunError("no searcher joined within network.join_timeout_ms")
        if missing:
            self.node.log(f"searchers {missing} did not join in time; the run starts without them")
            self.lost.update(missing)

    def broadcast(self, t: int) -> None:
        """Send ``b(t)``: each member its window and neighbours (docs/contracts.md, "Wire protocol"),
        the target what its policy reads.

        From the last known positions (``t_j``, ``q_j``): a searcher's window has the belief radius plus
        ``r_ms (t - 1 - t_j)`` (it may have moved since), its ``peers`` are the members within the decision
        radius at ``t - 1`` and its ``send_to`` those at ``t`` (:func:`common.model.neighbours.neighbour_sets`).
        """
        members = sorted(self.alive)
        known = {j: self.last[j] for j in members}
        mobility, shape, prior = self.geo.searcher_mobility, self.geo.shape, self.model.prior
        now, then = neighbour_sets_at(known, horizons=(t - 1, t), radius=self.decision_radius, mobility=mobility)
        deadline_ms = self.config["network"]["deadline_ms"]
        if self.recover and self.asks_step != t:  # not for a re-sent broadcast: its step's asks go on
            self.asks, self.asks_step = Asks(self.report_patience, [(t, j) for j in members], now=time.monotonic()), t
            self.truth_asks = Asks(self.truth_patience, ["truth"], now=time.monotonic())
        self.beliefs_sent = {}
        # The target's first, then the searchers' in increasing ids: a message that follows one of them
        # (a sense query, a neighbour's coverage of t from a higher id) shows that the receiver's is out too
        # (recovery asks on that evidence, :mod:`common.net.recovery`), and the target moves meanwhile.
        policy = self.config["target_policy"]
        payload = TargetBelief(
            t=t, prior=prior if policy == "learned" else None,
            positions=tuple((j, *known[j][1]) for j in members) if policy == "max_distance" else (),
        ).to_msgpack()
        self.beliefs_sent[None] = (t, payload)
        self.node.publish(self.keys.target_belief, payload, channel="belief")
        for j in members:
            t_j, q_j = known[j]
            rows, cols = window(q_j, self.belief_radius + mobility * max(t - 1 - t_j, 0), shape)
            payload = Belief(
                t=t, origin=(rows.start, cols.start), prior=prior[rows, cols], pi=self.model.pi,
                deadline_ms=deadline_ms, peers=tuple((k, *known[k][1]) for k in now[j]), send_to=then[j],
            ).to_msgpack()
            self.beliefs_sent[j] = (t, payload)
            self.node.publish(self.keys.belief(j), payload, channel="belief")

    def collect(self, t: int) -> None:
        """Handle events until the truth for ``t`` is in and every live member reported (or the deadline).

        With ``network.recover`` a report that is late by this server's usual wait is asked for again
        (:mod:`common.net.recovery`). A missing report at the deadline is missing evidence. A missing
        truth means the target missed the broadcast: it is sent again (idempotent by ``t``: the
        target re-sends its truth, a searcher its cached report), until it was sent ``MAX_RESENDS`` times
        and ``TARGET_SILENT_S`` passed.
        """
        deadline = time.monotonic() + self.deadline_s
        resent, began = 0, time.monotonic()
        while True:
            missing = [j for j in sorted(self.alive) if j not in self.reports]
            have_all = not missing
            now = time.monotonic()
            wake_s = None
            settled = self.node.settled()
            if self.asks is not None and missing:
                items = [(t, j) for j in missing]
                for _, j in self.asks.due(items, now) if settled else ():
                    ask = Ask(t=t, copies=self.report_patience.meter.copies)
                    self.node.ask(self.keys.report(j), ask, topic="report", channel="report")
                wake_s = self.asks.wake_s(items, now)
            if self.truth_asks is not None and self.truth is None and self.target_alive and None in self.beliefs_sent:
                if settled and self.truth_asks.due(["truth"], now):  # the truth or its belief was lost: the belief again
                    self.node.asked_again()
                    self.node.publish(self.keys.target_belief, self.beliefs_sent[None][1], channel="belief")
                truth_wake_s = self.truth_asks.wake_s(["truth"], now)
                wake_s = truth_wake_s if wake_s is None else min(wake_s, truth_wake_s)
            if self.truth is not None and (have_all or now >= deadline):
                if not have_all:
                    self.node.log(f"step {t}: no report from searchers {missing} by the deadline")
                return
            if self.truth is None and not self.target_alive:
                away_s = now - (self.target_lost_at or now)
                if away_s >= self.wait_target_s:
                    raise RunError(f"the target process is gone (step {t})" + (
                        f" and did not come back within {self.wait_target_s:g} s" if self.wait_target_s > 0 else ""))
                self.node.pump(self.handle, self.wait_target_s - away_s)
                deadline = time.monotonic() + self.deadline_s  # the step's deadline runs from the target's return
                continue
            if now >= deadline:
                if resent >= MAX_RESENDS and now - began >= TARGET_SILENT_S:
                    raise RunError(f"no truth from the target for step {t} after {resent} broadcasts in "
                                   f"{now - began:.0f} s")
                resent += 1
                self.node.log(f"step {t}: no truth from the target by the deadline; broadcasting b({t}) again")
                self.broadcast(t)
                deadline = now + self.deadline_s
                continue
            self.node.pump(self.handle, deadline - now if wake_s is None else min(wake_s, deadline - now))

    def save(self, t: int, *, trace_bytes: int, wall_s: float) -> None:
        """The checkpoint of the end of step ``t`` (:mod:`common.runtime.checkpoint`), once ``b(t+1)`` is out."""
        write_checkpoint(self.checkpoint, {
            "role": "server", "id": None, "run_id": self.keys.run_id, "t": t, "model": self.model.state(),
            "last": {str(j): [tj, *pos] for j, (tj, pos) in self.last.items()},
            "truth_last": [self.truth_last[0], *self.truth_last[1]], "members": sorted(self.alive),
            "lost": sorted(self.lost), "trace_bytes": trace_bytes, "wall_s": wall_s,
            "config_hash": config_hash(self.config),
        })

    def run(self) -> dict:
        config, resume = self.config, self.resume
        if resume is not None:
            ended = _ended_trace(self.out / "trace.jsonl", after_byte=resume["trace_bytes"])
            if ended is not None:  # killed after the end record: the run is over, the members may still wait
                self.node.log(f"the run was already over when this server was killed (its trace ends at step "
                              f"{ended['steps'] - 1}); keeping the trace and telling the members to stop again")
                self.t = ended["steps"] - 1
                self.announce("ready")
                self.finish("detected" if ended["detected_at"] is not None else "max_steps")
                return {**{k: v for k, v in ended.items() if k != "type"}, "wall_s": None, "already_over": True}
        with TraceWriter(self.out / "trace.jsonl",
                         resume_at_byte=None if resume is None else resume["trace_bytes"]) as trace:
            if resume is None:
                trace.write(header_record(config, mode="run", target_table=self.value.config_hash,
                                          run_id=self.keys.run_id))
                self.wait_for_members(set(self.ids))
                t = 0
            else:  # the members of the step to do again; any other is (or stays) lost
                self.wait_for_members(set(resume["members"]))
                t = resume["t"] + 1
                self.node.log(f"resumed from the checkpoint of step {resume['t']}; broadcasting b({t}) again")
            self.announce("ready")
            start = time.perf_counter() - (0.0 if resume is None else resume["wall_s"])
            detected_at = correct = None
            self.t = t
            self.node.steps_begin()
            self.broadcast(t)
            while True:
                self.collect(t)
                reports = {}
                for sid in self.ids:
                    msg = self.reports.get(sid)
                    if msg is None:
                        reports[sid] = (self.last[sid][1], None)
                    else:
                        reports[sid] = (msg.pos, list(msg.bits))
                        self.last[sid] = (t, msg.pos)
                record = self.model.step(t=t, reports=reports, target=self.truth.pos)
                self.truth_last = (t, self.truth.pos)
                done = record["detected"] or t + 1 >= config["max_steps"]
                if not done:
                    self.t, self.reports, self.truth = t + 1, {}, None
                    self.lost -= self.back  # the searchers that joined again are members from here on
                    self.alive |= self.back
                    self.back.clear()
                    self.broadcast(t + 1)
                trace.write(record)
                if self.recorder is not None:  # main thread (rerun's set_time is thread-local)
                    self.recorder.server_step(record)
                    self.recorder.flush()  # before the status line: "status t" means step t is on disk
                if self.checkpoint is not None and not done:
                    self.save(t, trace_bytes=trace.size(), wall_s=time.perf_counter() - start)
                if self.status:
                    self.announce("status " + json.dumps({
                        "t": t, "entropy": record["entropy"], "max_cell_entropy": record["max_cell_entropy"],
                        "live": len(self.alive), "searchers": len(self.ids),
                        # the searchers in the run (a restarted one once let back): a Stop reaches each of them
                        "members": sorted(self.alive | self.back | self.rejoining),
                        "messages": self.node.counts["sent"] + self.node.counts["received"],
                        "detected": record["detected"],
                    }))
                if done:
                    if record["detected"]:
                        detected_at, correct = t, record["peak"] == record["target"]
                    break
                t += 1
            end = end_record(steps=t + 1, detected_at=detected_at, correct=correct)
            wall_s = time.perf_counter() - start
            trace.write(end)
        self.finish("detected" if detected_at is not None else "max_steps")
        return {**{k: v for k, v in end.items() if k != "type"}, "wall_s": wall_s}

    def finish(self, reason: str) -> None:
        """Tell every role the run is over, and wait (bounded) for their tokens to go."""
        self.finishing = True
        self.node.publish(self.keys.stop, Stop(t=self.t, reason=reason))
        give_up = time.monotonic() + STOP_WAIT_S
        while (self.alive or self.target_alive) and time.monotonic() < give_up:
            match self.node.next_event(give_up - time.monotonic()):
                case Liveliness() as event:
                    self.on_alive(event)
                case Request(topic="join", query=query):
                    self.node.reply_error(query, "the run is over")

    def announce(self, line: str) -> None:
        if self.status or not line.startswith("status"):
            print(line, flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mts-server", description="The mts server process (the zenoh router).")
    add_config_args(parser)
    add_endpoint_args(parser, server=True)
    parser.add_argument("--out", metavar="DIR", help="run directory (default: a new folder under runs/)")
    parser.add_argument("--status", action="store_true", help="print one status line per step on stdout")
    parser.add_argument("--wait-target-s", type=float, default=0.0, metavar="S",
                        help="when the target's liveliness token goes, wait up to S seconds for it to come back "
                             "(a restarted target) before the run fails (default 0: fail at once)")
    add_record_args(parser)
    add_checkpoint_args(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return role_main("server", lambda: _serve(args))


def _serve(args: argparse.Namespace) -> int:
    with RoleProcess(args, role="server", checkpoint_fields=SERVER_CHECKPOINT, lookahead=False) as shell:
        resume = shell.resume
        config = resolve_config(args)
        if resume is not None and resume.get("config_hash") != config_hash(config):
            raise ConfigError(f"--resume: {args.checkpoint} is the checkpoint of a run with another config; "
                              "resume with the --config, --set and --seed arguments it was started with")
        args.listen = args.listen or [DEFAULT_ENDPOINT]
        secure = secure_args(args, role="server")
        out = new_run_dir(args.out)
        value = target_value(config, quiet=True)
        # resuming: the killed process's listening port may take a moment to be free again
        node = shell.open_router(config=config, secure=secure, retry_s=5.0 if resume is not None else 0.0)
        node.subscribe(shell.keys.report_all, "report")
        node.subscribe(shell.keys.truth, "truth")
        node.queryable(shell.keys.join, "join")
        node.queryable(shell.keys.belief_all, "ask_belief")
        node.watch_alive()
        node.declare_alive("server")
        print("listening " + " ".join(listen_locators(node.session)), flush=True)
        recorder = shell.ready(config)
        server = Server(node, config, value, out, status=args.status, recorder=recorder,
                        checkpoint=args.checkpoint, resume=resume, wait_target_s=args.wait_target_s)
        try:
            result = server.run()
        except BaseException:
            server.finish("interrupted" if not isinstance(sys.exc_info()[1], RunError) else "error")
            raise
        already_over = result.pop("already_over", False)
        summary = {
            **result,
            "processes": [{"role": "server", "id": None, "pid": os.getpid(), "exit_code": 0}],
            "messages": dict(node.counts),
        }
        if not (already_over and _summary_of(out / "summary.json", result)):  # the killed server's, if it wrote it
            write_json(out / "summary.json", summary)
        if not args.status:
            found = (f"detected at step {result['detected_at']}" if result["detected_at"] is not None
                     else f"not detected within {result['steps']} steps")
            print(f"done: {found}; trace and summary in {out}", flush=True)
    return 0


def _ended_trace(path: Path, *, after_byte: int) -> dict | None:
    """The end record of the trace at ``path`` if the trace holds one beyond ``after_byte`` (the checkpoint's
    size), else None (the run was not over: resume it)."""
    try:
        if path.stat().st_size <= after_byte:
            return None
        _, _, end = read_trace(path)
    except (OSError, DecodeError):
        return None
    return end


def _summary_of(path: Path, result: dict) -> bool:
    """``path`` holds the summary of the run whose end is ``result`` (written before the kill)."""
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and all(summary.get(k) == result[k] for k in ("steps", "detected_at", "correct"))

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
from collections.abc import Callable
from pathlib import Path

from common.contract.messages import Ask, JoinReply, JoinRequest, Stop, check_join
from common.contract.rundir import new_run_dir, write_json
from common.contract.trace import read_trace
from common.errors import ConfigError, DecodeError, RunError
from common.model.agents import ServerModel
from common.model.records import end_record, header_record
from common.model.target_learning import TargetValue
from common.net.node import Endpoint, Event, Liveliness, Request, Sample
from common.net.session import listen_locators, secure_options
from common.runtime.args import add_config_args, add_endpoint_args, add_record_args, endpoints_of, resolve_config
from common.runtime.checkpoint import ServerCheckpoint, add_checkpoint_args, config_hash, restoring
from common.runtime.lineproto import LineWriter
from common.runtime.logs import add_log_level_arg
from common.runtime.role import RoleProcess, role_main
from common.runtime.tables import target_value
from server.broadcast import Broadcaster
from server.collect import StepInbox
from server.membership import Membership
from server.sink import StepSink

# A live target's truth missing: the step is broadcast again, at least MAX_RESENDS times and for at least
# TARGET_SILENT_S (a short deadline under loss without recovery must not take a silent spell for a broken target)
MAX_RESENDS = 5
TARGET_SILENT_S = 10.0
STOP_WAIT_S = 5.0


class Server:
    def __init__(self, node: Endpoint, config: dict, value: TargetValue, out: Path, *, status: bool = False,
                 recorder=None, checkpoint: str | None = None, resume: ServerCheckpoint | None = None,
                 wait_target_s: float = 0.0, lines: LineWriter | None = None):
        self.node, self.keys = node, node.keys
        self.config = config
        self.value = value
        self.sink = StepSink(out / "trace.jsonl", lines=lines or LineWriter(with_status=status), recorder=recorder,
                             checkpoint=checkpoint)
        self.model = ServerModel(config=config, value=value)
        ids = [s["id"] for s in config["searchers"]]
        self.members = Membership(ids, awaited=None if resume is None else resume.members,
                                  lost=() if resume is None else resume.lost)
        self.inbox = StepInbox(node, config, ids=ids)  # the reports and the truth of the step being collected
        self.sender = Broadcaster(node, config)
        self.wait_target_s = wait_target_s  # how long a lost target may take to come back (a restarted one)
        self.resume = resume
        if resume is not None:
            with restoring(checkpoint):
                self.model.restore(resume.model)
            self.inbox.restore(resume)

    @property
    def t(self) -> int:
        """The step being collected."""
        return self.inbox.t

    # ------------------------------------------------------------ events
    def handle(self, event: Event) -> None:
        match event:
            case Sample(topic="report", key=key, payload=payload, recovered=recovered):
                self.inbox.on_report(key, payload, lost=self.members.lost, recovered=recovered)
            case Sample(topic="truth", payload=payload):
                self.inbox.on_truth(payload)
            case Liveliness():
                self.on_alive(event)
            case Request(topic="join"):
                self.on_join(event)
            case Request(topic="ask_belief"):
                self.sender.on_ask(event, ids=self.members.ids)

    def on_alive(self, event: Liveliness) -> None:
        change = self.node.liveliness(event)
        if change is None:
            return
        role, node_id = change
        if role == "target":
            outcome = self.members.target_token(alive=event.alive, t=self.t, now=time.monotonic(),
                                                truth_in=self.inbox.truth is not None)
        elif role == "searcher":
            outcome = self.members.searcher_token(node_id, alive=event.alive, t=self.t)
        else:
            return
        if outcome.reject is not None:
            self.node.reject(outcome.reject)
        if outcome.log is not None:
            self.node.log(outcome.log)
        if outcome.rebroadcast:
            self.broadcast(self.t)

    def on_join(self, event: Request) -> None:
        node, query = self.node, event.query
        request = node.accept(lambda: self._join_request(event), query=query)
        if request is None:
            return
        sid, refused = self.members.join(request, t=self.t)
        if refused is not None:
            node.reply_error(query, refused)
        elif request.role == "target":
            node.reply(query, event.key, JoinReply(role="target", id=0, config=self.config, pd=None, pf=None))
        else:
            sensor = self.config["searchers"][self.members.ids.index(sid)]
            node.reply(query, event.key, JoinReply(role="searcher", id=sid, config=self.config,
                                                   pd=sensor["pd"], pf=sensor["pf"]))

    def _join_request(self, event: Request) -> JoinRequest:
        """The join asked on ``event.key``, its payload's role and id the key's (:func:`check_join`)."""
        request = JoinRequest.from_msgpack(event.payload)
        check_join(request, key_identity=self.keys.parse_join(event.key))
        return request

    # ------------------------------------------------------------ the run
    def wait_for_members(self, expected: set[int]) -> None:
        """Until the ``expected`` searchers and the target are alive, or ``join_timeout_ms`` passes."""
        give_up = time.monotonic() + self.config["network"]["join_timeout_ms"] / 1000.0
        while not self.members.ready(expected):
            remaining = give_up - time.monotonic()
            if remaining <= 0:
                break
            self.node.pump(self.handle, remaining)
        missing = self.members.start(expected)
        if missing:
            self.node.log(f"searchers {missing} did not join in time; the run starts without them")

    def broadcast(self, t: int) -> None:
        """Send ``b(t)`` to the members and the target (:class:`server.broadcast.Broadcaster`); the waits of
        step ``t`` begin (not again for a broadcast sent again: its step's asks go on)."""
        members = sorted(self.members.alive)
        node, keys = self.node, self.keys

        def ask_report(item, copies: int) -> None:
            node.ask(keys.report(item[1]), Ask(t=item[0], copies=copies), topic="report", channel="report")

        self.inbox.begin(t, members, alive=lambda: self.members.alive, ask_report=ask_report,
                         ask_truth=lambda item, copies: self.sender.target_again(),
                         truth_askable=lambda: self.members.target_alive and None in self.sender.sent)
        self.sender.send(t, {j: self.inbox.last[j] for j in members}, prior=self.model.prior, pi=self.model.pi)

    def collect(self, t: int) -> None:
        """Handle events until the truth for ``t`` is in and every live member reported (or the deadline).

        With ``network.recover`` a report that is late by this server's usual wait is asked for again
        (:mod:`common.net.recovery`). A missing report at the deadline is missing evidence. A missing
        truth means the target missed the broadcast: it is sent again (idempotent by ``t``: the
        target re-sends its truth, a searcher its cached report), until it was sent ``MAX_RESENDS`` times
        and ``TARGET_SILENT_S`` passed.
        """
        inbox, members, node = self.inbox, self.members, self.node
        deadline_s = self.config["network"]["deadline_ms"] / 1000.0
        deadline = time.monotonic() + deadline_s
        resent, began = 0, time.monotonic()
        while True:
            missing = inbox.missing(members.alive)
            now = time.monotonic()
            settled = node.settled()
            wake_s = inbox.report_wait.poll(now, settled=settled, missing=[(t, j) for j in missing])
            truth_wake_s = inbox.truth_wait.poll(now, settled=settled)
            wake_s = truth_wake_s if wake_s is None else wake_s if truth_wake_s is None else min(wake_s, truth_wake_s)
            if inbox.truth is not None and (not missing or now >= deadline):
                if missing:
                    node.log(f"step {t}: no report from searchers {missing} by the deadline")
                return
            if inbox.truth is None and not members.target_alive:
                away_s = now - (members.target_lost_at or now)
                if away_s >= self.wait_target_s:
                    raise RunError(f"the target process is gone (step {t})" + (
                        f" and did not come back within {self.wait_target_s:g} s" if self.wait_target_s > 0 else ""))
                node.pump(self.handle, self.wait_target_s - away_s)
                deadline = time.monotonic() + deadline_s  # the step's deadline runs from the target's return
                continue
            if now >= deadline:
                if resent >= MAX_RESENDS and now - began >= TARGET_SILENT_S:
                    raise RunError(f"no truth from the target for step {t} after {resent} broadcasts in "
                                   f"{now - began:.0f} s")
                resent += 1
                node.log(f"step {t}: no truth from the target by the deadline; broadcasting b({t}) again")
                self.broadcast(t)
                deadline = now + deadline_s
                continue
            node.pump(self.handle, deadline - now if wake_s is None else min(wake_s, deadline - now))

    def checkpoint(self, t: int, *, start: float) -> Callable[[int], ServerCheckpoint]:
        """The checkpoint of the end of step ``t`` (:mod:`common.runtime.checkpoint`), once ``b(t+1)`` is out,
        given the trace's size (``start``: when the run's wall time began)."""
        return lambda trace_bytes: ServerCheckpoint(
            run_id=self.keys.run_id, t=t, model=self.model.state(), last=dict(self.inbox.last),
            truth_last=self.inbox.truth_last, members=tuple(sorted(self.members.alive)),
            lost=tuple(sorted(self.members.lost)), trace_bytes=trace_bytes, wall_s=time.perf_counter() - start,
            config_hash=config_hash(self.config))

    def status(self, t: int, record: dict) -> dict:
        """The status line of step ``t`` (``--status``)."""
        return {
            "t": t, "entropy": record["entropy"], "max_cell_entropy": record["max_cell_entropy"],
            "live": len(self.members.alive), "searchers": len(self.members.ids),
            # the searchers in the run (a restarted one once let back): a Stop reaches each of them
            "members": self.members.in_run(),
            "messages": self.node.counts["sent"] + self.node.counts["received"],
            "detected": record["detected"],
        }

    def run(self) -> dict:
        resume = self.resume
        if resume is not None:
            ended = _ended_trace(self.sink.path, after_byte=resume.trace_bytes)
            if ended is not None:  # killed after the end record: the run is over, the members may still wait
                return self.over_already(ended)
        with self.sink.open(resume_at_byte=None if resume is None else resume.trace_bytes) as sink:
            if resume is None:
                sink.write(header_record(self.config, mode="run", target_table=self.value.config_hash,
                                         run_id=self.keys.run_id))
                self.wait_for_members(set(self.members.ids))
                self.inbox.t = 0
            else:  # the members of the step to do again; any other is (or stays) lost
                self.wait_for_members(set(resume.members))
                self.node.log(f"resumed from the checkpoint of step {resume.t}; broadcasting b({self.t}) again")
            if self.sink.recorder is not None:
                # its stream open (rerun imported, styles sent) before the first step: when the members join faster
                # than rerun imports, the import's GIL would slow the first steps (docs/performance.md, "Recording")
                self.sink.recorder.open()
            sink.lines.ready()
            start = time.perf_counter() - (0.0 if resume is None else resume.wall_s)
            end = self.steps(sink, start=start)
            wall_s = time.perf_counter() - start
            sink.write(end)
        self.finish("detected" if end["detected_at"] is not None else "max_steps")
        return {**{k: v for k, v in end.items() if k != "type"}, "wall_s": wall_s}

    def steps(self, sink: StepSink, *, start: float) -> dict:
        """The steps from ``self.t`` on, until detection or ``max_steps``: the trace's end record."""
        t, detected_at, correct = self.t, None, None
        self.node.steps_begin()
        self.broadcast(t)
        while True:
            self.collect(t)
            record = self.model.step(t=t, reports=self.inbox.fold(t), target=self.inbox.truth.pos)
            done = record["detected"] or t + 1 >= self.config["max_steps"]
            if not done:
                self.inbox.next_step()
                self.members.next_step()  # the searchers that joined again are members from here on
                self.broadcast(t + 1)
            sink.step(record, checkpoint=None if done else self.checkpoint(t, start=start),
                      status=lambda t=t, record=record: self.status(t, record))
            if done:
                if record["detected"]:
                    detected_at, correct = t, record["peak"] == record["target"]
                return end_record(steps=t + 1, detected_at=detected_at, correct=correct)
            t += 1

    def over_already(self, ended: dict) -> dict:
        """Resumed after the trace's end record: keep the trace, tell the members to stop again."""
        self.node.log(f"the run was already over when this server was killed (its trace ends at step "
                      f"{ended['steps'] - 1}); keeping the trace and telling the members to stop again")
        self.inbox.t = ended["steps"] - 1
        self.sink.lines.ready()
        self.finish("detected" if ended["detected_at"] is not None else "max_steps")
        return {**{k: v for k, v in ended.items() if k != "type"}, "wall_s": None, "already_over": True}

    def finish(self, reason: str) -> None:
        """Tell every role the run is over, and wait (bounded) for their tokens to go."""
        self.members.finishing = True
        self.node.publish(self.keys.stop, Stop(t=self.t, reason=reason))
        give_up = time.monotonic() + STOP_WAIT_S
        while (self.members.alive or self.members.target_alive) and time.monotonic() < give_up:
            match self.node.next_event(give_up - time.monotonic()):
                case Liveliness() as event:
                    self.on_alive(event)
                case Request(topic="join", query=query):
                    self.node.reply_error(query, "the run is over")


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
    add_log_level_arg(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return role_main("server", lambda: _serve(args), log_level=args.log_level)


def _serve(args: argparse.Namespace) -> int:
    with RoleProcess(args, role="server", checkpoint=ServerCheckpoint, lookahead=False) as shell:
        resume = shell.resume
        config = resolve_config(args)
        if resume is not None and resume.config_hash != config_hash(config):
            raise ConfigError(f"--resume: {args.checkpoint} is the checkpoint of a run with another config; "
                              "resume with the --config, --set and --seed arguments it was started with")
        endpoints = endpoints_of(args, server=True)
        secure = secure_options(endpoints, role="server")
        out = new_run_dir(args.out)
        value = target_value(config, quiet=True)
        # resuming: the killed process's listening port may take a moment to be free again
        node = shell.open_router(config=config, endpoints=endpoints, secure=secure,
                                 retry_s=5.0 if resume is not None else 0.0)
        node.subscribe(shell.keys.report_all, "report")
        node.subscribe(shell.keys.truth, "truth")
        node.queryable(shell.keys.join_all, "join")
        node.queryable(shell.keys.belief_all, "ask_belief")
        node.watch_alive()
        node.declare_alive("server")
        lines = LineWriter(with_status=args.status)
        lines.listening(listen_locators(node.session))
        recorder = shell.ready(config)
        server = Server(node, config, value, out, lines=lines, recorder=recorder, checkpoint=args.checkpoint,
                        resume=resume, wait_target_s=args.wait_target_s)
        shell.mark("serving")  # it answers joins from here on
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
            lines.done(f"{found}; trace and summary in {out}")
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

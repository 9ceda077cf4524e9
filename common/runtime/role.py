"""The role shell (docs/ARCHITECTURE.md, "The role shell"): what the server, searcher and target processes share.

A role process is this shell around its protocol logic (``server.main.Server``,
``searcher.main.Searcher``, ``target.main.Target``), which holds the role's
model and handles typed events (:mod:`common.net.node`)::

    def main(argv=None) -> int:
        args = build_parser().parse_args(argv)             # add_log_level_arg(parser) among its arguments
        return role_main("target", lambda: _play(args), log_level=args.log_level)

    def _play(args) -> int:
        with RoleProcess(args, role="target", checkpoint=TargetCheckpoint, lookahead=False) as shell:
            reply = shell.join_run(timeout_s=...)          # a member: open its session, join the server
            recorder = shell.ready(reply.config)           # the recorder (or None), the kernels loaded
            target = Target(shell.node, reply.config, recorder=recorder, checkpoint=args.checkpoint,
                            resume=shell.resume)           # the checkpoint it resumes from, parsed (or None)
            ...                                            # subscribe, declare alive
            target.run()
        return 0

The server opens the run's router instead (:meth:`RoleProcess.open_router`) and calls
:meth:`RoleProcess.ready` once its members may join.

- :func:`role_main`: the role's logging (:mod:`common.runtime.logs`: ``<name>: <message>``
  on stderr, ``--log-level``), SIGTERM / SIGINT unwind the main thread, the exit codes are
  shared (0 done, 1 the run failed, 2 bad input, 128 + n killed by signal n), and
  a role started by ``mts run`` dies with its launcher.
- :class:`RoleProcess`: the checkpoint check and read (``--resume``), the kernels
  (and the server's rerun) loaded on a thread while the session opens (:func:`preload`), the
  session and its :class:`~common.net.node.Node`, the recorder, and at the end,
  whatever happened, the recorder closed, the stats written, the session closed.

Roles are started by command (``python -m server ...``), never by fork, so no
child inherits a zenoh runtime; ``common`` never imports the role packages.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from functools import partial

from common.contract.keys import Keys
from common.contract.messages import JoinReply
from common.contract.rundir import RECORDING_ID_ENV, recording_id_for
from common.errors import MtsError, RunError
from common.net.faults import PARTITION, load_faults
from common.net.node import Node
from common.net.session import Endpoints, close_session, open_member, open_session
from common.runtime import logs
from common.runtime.args import endpoints_of
from common.runtime.checkpoint import Checkpoint, check_resume_args, load_checkpoint
from common.runtime.warmup import warm_up

PARENT_ENV = "MTS_LAUNCHER_PID"  # set by mts run for every role: the launcher's pid


class Interrupted(BaseException):
    """Raised in a role's main thread by SIGINT / SIGTERM: unwind, close the session, exit 128 + signal."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_interrupted(signum, _frame) -> None:
    raise Interrupted(signum)


def die_with_parent() -> None:
    """If started by ``mts run``, get SIGTERM when the launcher dies (Linux ``PR_SET_PDEATHSIG``)."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if str(os.getppid()) != parent:  # the launcher died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def role_main(name: str, body: Callable[[], int], *, log_level: str = logs.DEFAULT_LEVEL) -> int:
    """Run a role's body with the shared exit codes: 0 done, 1 run failure, 2 bad input, 128+n signal n; its log
    lines as ``<name>: <message>`` on stderr from ``log_level`` up."""
    logs.setup(label=name, level=log_level)
    log = logs.logger(name.split()[0])
    signal.signal(signal.SIGTERM, _raise_interrupted)
    signal.signal(signal.SIGINT, _raise_interrupted)
    # a partition fault: the launcher cuts this process off from every other, and lets it back
    signal.signal(signal.SIGUSR1, lambda signum, frame: setattr(PARTITION, "active", True))
    signal.signal(signal.SIGUSR2, lambda signum, frame: setattr(PARTITION, "active", False))
    # A CPU-bound main thread holds the GIL for the switch interval (5 ms) while a zenoh
    # thread waits to hand over a sample: make the hand-over prompt (measured: milliseconds per round trip).
    sys.setswitchinterval(0.0005)
    try:
        die_with_parent()
        return int(body() or 0)
    except Interrupted as exc:
        log.warning("stopped by %s", exc)
        return 128 + exc.signum
    except RunError as exc:
        log.error("%s", exc)
        return 1
    except MtsError as exc:
        log.error("%s", exc)
        return 2


def process_age_s() -> float | None:
    """Seconds since this process was started (Linux ``/proc``; None elsewhere)."""
    try:
        with open("/proc/self/stat", encoding="ascii") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
        return time.clock_gettime(time.CLOCK_BOOTTIME) - int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


def preload(kernels: Callable[[], None], *, rerun: bool) -> threading.Event:
    """Load the role's compiled ``kernels`` and then, with ``rerun`` (the recording server), rerun on
    a thread, started first thing in a role: that work then overlaps the role's session opening and
    join instead of following them. Returns an event set once the kernels are loaded: wait for it
    before building the role's model. Nothing waits for rerun: the server's recorder needs it only
    at its first checkpoint (its import then waits for this one if it is not done), so the server
    answers the joins without it; the members never import it (their recorders write a journal
    only). Importing rerun costs about 0.5 s of CPU, in every one of the m + 2 processes that
    start at once (docs/performance.md, "Recording").
    """
    loaded = threading.Event()

    def load() -> None:
        try:
            kernels()
        finally:
            loaded.set()
        if rerun:
            from common.recording.sdk import load as load_rerun

            load_rerun()  # for its cost, off the main thread

    threading.Thread(target=load, name="preload", daemon=True).start()  # a role that ends early need not wait for it
    return loaded


def open_recorder(args, *, role: str, role_id: int | None, config: dict):
    """This role's :class:`common.recording.Recorder` for ``--record DIR``, or None without it.

    Only the server's recorder uses rerun (from its first checkpoint on; :func:`preload` imports
    it before); a member's writes its journal only, which the merge turns into rerun data. The id is
    ``--recording-id``, else ``$MTS_RECORDING_ID`` (set by ``mts run``), else
    :func:`common.contract.rundir.recording_id_for` of the run id.
    """
    if not getattr(args, "record", None):
        return None
    from common.recording.files import part_path
    from common.recording.recorder import Recorder

    rid = args.recording_id or os.environ.get(RECORDING_ID_ENV) or recording_id_for(args.run_id)
    try:
        path = part_path(args.record, role, role_id)
        # a member writes its journal only (no rerun in its process): the merge converts it
        return Recorder(path, recording_id=rid, role=role, role_id=role_id, config=config,
                        **({} if role == "server" else {"checkpoint_steps": None}))
    except OSError as exc:  # the folder
        raise RunError(f"cannot write the recording in {args.record}: {exc.strerror or exc}") from None
    except RuntimeError as exc:  # rerun's file sink ("Failed to create file: ...")
        raise RunError(f"cannot write the recording in {args.record}: {exc}") from None


class RoleProcess:
    """Start-up and teardown of one role process; ``with RoleProcess(args, ...) as shell:``.

    On entry: ``--resume`` needs ``--checkpoint FILE``, whose checkpoint (of this
    role, id and run: a ``checkpoint``, parsed) becomes :attr:`resume`; the
    kernels (with ``lookahead``, the searchers' too) and, for the recording
    server, rerun start loading on a thread. On exit, whatever happened: the recorder closed,
    the stats (``--stats FILE``: the counters and :attr:`stats`) written, the
    session closed.
    """

    def __init__(self, args: argparse.Namespace, *, role: str, node_id: int | None = None,
                 checkpoint: type[Checkpoint], lookahead: bool):
        self.args = args
        self.role = role
        self.node_id = node_id
        self.keys = Keys(args.run_id)
        self.node: Node | None = None
        self.recorder = None
        self.stats: dict = {"role": role, "id": node_id, "start": {}}
        self._stack = contextlib.ExitStack()
        check_resume_args(args)
        self.resume: Checkpoint | None = load_checkpoint(
            args.checkpoint, checkpoint, node_id=node_id, run_id=args.run_id) if args.resume else None
        self._loading = preload(partial(warm_up, lookahead=lookahead), rerun=bool(args.record) and role == "server")

    def mark(self, stage: str) -> None:
        """Note in the stats' ``start`` how long this process took to reach ``stage`` (``joined``, ``ready``,
        ``serving``): seconds since it was started and its CPU seconds (every thread) by then."""
        age = process_age_s()
        self.stats["start"][stage] = {"s": None if age is None else round(age, 3),
                                      "cpu_s": round(time.process_time(), 3)}

    @property
    def name(self) -> str:
        """``server``, ``target``, ``searcher <id>`` (``searcher ?`` until the server handed out its id)."""
        if self.role != "searcher":
            return self.role
        return f"searcher {'?' if self.node_id is None else self.node_id}"

    def __enter__(self) -> RoleProcess:
        return self

    def __exit__(self, *exc_info) -> None:
        with self._stack:  # the session closes last
            steps_cpu = {}
            if self.recorder is not None:
                self.stats["recording"] = self.recorder.cost()
                if self.node is not None:  # the steps' CPU ends here: the close is the recording's, counted apart
                    steps_cpu = {"step_cpu_s": self.node.step_cpu_s()}
                cpu = time.process_time()
                self.recorder.close()
                # the last checkpoint and rerun writing it out, every thread of the process
                self.stats["recording"]["close_cpu_s"] = round(time.process_time() - cpu, 4)
            if self.node is not None:
                if self.node.cpu_at_steps is not None:  # the CPU of the whole start-up, to the first step
                    self.stats["start"]["steps"] = {"cpu_s": round(self.node.cpu_at_steps, 3)}
                self.node.write_stats(self.args.stats, **self.stats, **steps_cpu)

    # -------------------------------------------------------------- sessions
    def open_router(self, *, config: dict, endpoints: Endpoints, secure: dict | None, retry_s: float = 0.0) -> Node:
        """The server's session: the run's zenoh router on ``endpoints.listen`` (its admin space on, for
        :func:`common.net.session.listen_locators`), with the message faults of ``--faults``."""
        args = self.args
        session = open_session(mode="router", listen=endpoints.listen, connect=endpoints.connect, adminspace=True,
                               options=secure, retry_s=retry_s)
        self._stack.callback(lambda: close_session(session))
        self.node = Node(session, self.keys, name=self.name, logger=logs.logger(self.role),
                         faults=load_faults(args.faults, seed=config["seed"], name=self.name))
        return self.node

    def join_run(self, *, timeout_s: float) -> JoinReply:
        """A member's session (a client or peer of the router at ``--connect``) and its join: the run's
        config, and this member's id (handed out by the server when ``--id`` was not given).

        Resuming, a refusal is retried until ``timeout_s``: the server refuses the id as
        taken until it has seen the killed process go."""
        args = self.args
        endpoints = endpoints_of(args, server=False)
        session = open_member(endpoints, role=self.role, node_id=self.node_id, retry_s=timeout_s)
        self._stack.callback(lambda: close_session(session))
        self.stats["zenoh_mode"] = endpoints.mode
        self.node = Node(session, self.keys, name=self.name, logger=logs.logger(self.role))
        self.node.wait_server_s = args.wait_server_s
        reply = self.node.join(role=self.role, node_id=self.node_id, timeout_s=timeout_s,
                               patient=self.resume is not None)
        if self.role == "searcher":
            self.node_id = self.stats["id"] = reply.id
            logs.setup(label=self.name, level=args.log_level)  # its lines name its id from here on
        self.node.name = self.name
        self.node.faults = load_faults(args.faults, seed=reply.config["seed"], name=self.name)
        self.mark("joined")
        return reply

    def ready(self, config: dict):
        """Open the recorder (``--record DIR``; None without it) and wait for the kernels: the role's
        model can be built now."""
        self.recorder = open_recorder(self.args, role=self.role, role_id=self.node_id, config=config)
        if self.recorder is not None and self.recorder.checkpoint_steps is not None:
            # its stream and static data (tens of ms) while the members join, not in a step
            threading.Thread(target=self.recorder.open, name="recorder-open", daemon=True).start()
        self._loading.wait()
        self.mark("ready")
        return self.recorder

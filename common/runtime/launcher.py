"""``mts run``'s launcher: the server, N searchers and the target as OS processes on this machine.

Roles are started by command (``python -m server ...``), never by fork, so no
child inherits a zenoh runtime. The launcher reads the server's stdout (its
endpoint, ``ready``, one status line per step: :mod:`common.runtime.lineproto`) and
executes the schedule of the ``[[process]]`` faults of ``--faults``
(:mod:`common.runtime.schedule`) when the server reports their step: SIGKILL, SIGSTOP /
SIGCONT, SIGUSR1 / SIGUSR2 (a partition), and a restart from the role's checkpoint
(docs/restarts.md, "Restarts").

With ``hosts`` (``mts run --hosts FILE``: :mod:`common.contract.hostsfile`), each role runs on
its host (the host's command prefix before its command), every host but the server's runs an
``mts router`` linked to the server's and to the routers before it, and each role is a
client of its own host's router (docs/hosts.md, "mts run --hosts").
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from common.contract.faultsfile import ProcessFault
from common.contract.hostsfile import Host, Hosts
from common.contract.rundir import RECORDING_ID_ENV
from common.errors import RunError
from common.runtime import lineproto
from common.runtime.logs import DEFAULT_LEVEL, logger
from common.runtime.role import PARENT_ENV
from common.runtime.schedule import Fault, process_schedule

log = logger("launcher")

# Members on the server's host are zenoh peers that link to each other in a full mesh, and every link costs its
# keep-alives: measured here (2 cores), an idle peer in a mesh of 33 uses 30 ms of CPU a second, a client of the
# router 3 ms. Above this many members (searchers and the target) the roles are clients (--link client): the
# router's hop costs less than the mesh (docs/decisions.md, "Topology").
PEER_MESH_MAX = 8


def member_link(searchers: int) -> str:
    """The ``--link`` of a run's members: ``auto`` (peers, on the server's host) for a small team, else ``client``."""
    return "client" if searchers + 1 > PEER_MESH_MAX else "auto"

STOP_GRACE_S = 10.0
FAILED_SERVER_GRACE_S = 1.0  # ... after a server that exited non-zero


def _with_free_port(endpoint: str) -> str:
    """``tcp/127.0.0.1:0`` -> ``tcp/127.0.0.1:<a free port>``; other endpoints unchanged."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto not in ("tcp", "udp", "tls") or port != "0":
        return endpoint
    family = socket.AF_INET6 if host.startswith("[") else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.bind((host.strip("[]"), 0))
        return f"{proto}/{host}:{probe.getsockname()[1]}"


def _connectable(endpoint: str) -> str:
    """Where clients connect for a listen endpoint (a wildcard address means this host's loopback)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if host in ("0.0.0.0", "[::]"):
        host = "127.0.0.1" if host == "0.0.0.0" else "[::1]"
    return f"{proto}/{host}:{port}"


@dataclass
class Role:
    role: str
    id: int | None
    argv: list[str]
    log_path: Path
    stats_path: Path
    proc: subprocess.Popen | None = None
    exit_code: int | None = None
    earlier: list[dict] = field(default_factory=list)  # killed and restarted incarnations
    restart_pending: bool = False  # killed, to be started again
    # the run's end overtook a planned restart: killed and not yet started again, or started again and still
    # running (joining, catching up) when the server had ended; either way the fault was survived
    restart_overtaken: bool = False
    killed_for_good: bool = False  # a searcher the faults file kills with no restart: the run goes on without it
    host: str | None = None  # a router's host (mts run --hosts)

    @property
    def label(self) -> str:
        if self.role == "router":
            return f"router {self.host}"
        return self.role if self.id is None else f"{self.role} {self.id}"


@dataclass
class ServerOutput:
    """What the server prints on stdout for the launcher: its endpoint, readiness, per-step status."""

    endpoint: str | None = None
    listening_at: float | None = None
    ready_at: float | None = None
    first_step_at: float | None = None
    status: dict = field(default_factory=dict)
    started: threading.Event = field(default_factory=threading.Event)
    lock: threading.Lock = field(default_factory=threading.Lock)


def _signal(proc: subprocess.Popen, signum: int) -> None:
    """Send ``signum`` to ``proc`` if it is still running."""
    try:
        proc.send_signal(signum)
    except ProcessLookupError:
        pass


def _resume(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        _signal(proc, signal.SIGCONT)


def _read_server(stream, out: ServerOutput, on_step: Callable[[int], None]) -> None:
    """Follow the server's protocol lines (:func:`common.runtime.lineproto.parse`) until its stdout closes."""
    for text in stream:
        line = lineproto.parse(text)
        if line is None:
            continue
        with out.lock:
            if line.word == "listening":
                out.endpoint = line.locators[0]
                out.listening_at = time.monotonic()
                out.started.set()
            elif line.word == "ready":
                out.ready_at = time.monotonic()
            elif line.word == "status":
                out.status = line.status
                if out.first_step_at is None:
                    out.first_step_at = time.monotonic()
        if line.word == "status":
            on_step(int(line.status.get("t", -1)))
    out.started.set()  # the server's stdout closed: stop waiting for it


class Launcher:
    """Start the server, wait for its endpoint, start the target and searchers, wait for all.

    With ``recording_id``, every role records its part of the run's Rerun
    recording into ``out/recording/`` (``--record out``) under that id (passed
    in ``$MTS_RECORDING_ID``); merging the parts is the caller's job, once all
    roles ended.
    """

    def __init__(self, *, out: Path, run_id: str, config_argv: list[str], searcher_ids: list[int],
                 listen: str, faults: str | None, join_timeout_s: float,
                 process_faults: tuple[ProcessFault, ...] = (), recording_id: str | None = None,
                 secure: str | None = None, log_level: str = DEFAULT_LEVEL, hosts: Hosts | None = None):
        self.out = out
        self.log_level = log_level  # every role gets --log-level
        self.run_id = run_id
        self.recording_id = recording_id
        self.config_argv = config_argv
        self.searcher_ids = searcher_ids
        self.listen = listen
        self.secure = secure  # the credentials folder of secure mode: every role gets --secure DIR
        self.hosts = hosts  # where each role runs (mts run --hosts); None: every role on this machine
        self.faults = faults
        self.join_timeout_s = join_timeout_s
        self.server_out = ServerOutput()
        self.roles: list[Role] = []
        self.t_launch = time.monotonic()
        self.process_faults = tuple(process_faults)
        self.schedule = process_schedule(self.process_faults)  # executed by this launcher's signals
        self.fault_log: list[str] = []
        self._timers: list[threading.Timer] = []  # restarts and the ends of stalls, cancelled by stop()
        self._lock = threading.Lock()  # the restart timers against stop()
        self._stopping = False
        (out / "logs").mkdir(parents=True, exist_ok=True)

    def _role(self, role: str, node_id: int | None, module: str, extra: list[str], *,
              prefix: tuple[str, ...] = ()) -> Role:
        stem = role if node_id is None else f"{role}-{node_id}"
        stats = self.out / "logs" / f"{stem}.stats.json"
        argv = [*prefix, sys.executable, "-m", module, "--run-id", self.run_id, "--stats", str(stats),
                "--log-level", self.log_level, *extra]
        if self.faults:
            argv += ["--faults", self.faults]
        if self.recording_id is not None:
            argv += ["--record", str(self.out)]
        if self.secure is not None:
            argv += ["--secure", self.secure]
        if self._restart_after(role, node_id) is not None:  # a role to restart checkpoints every step
            (self.out / "checkpoints").mkdir(exist_ok=True)
            argv += ["--checkpoint", str(self.out / "checkpoints" / f"{stem}.json")]
        server_after_s, target_after_s = self._restart_after("server", None), self._restart_after("target", None)
        if role != "server":  # a member that loses the server waits for it: a restarted one, or the link back
            # after this member was frozen or cut off past the lease (if the server died, wait() ends the run)
            argv += ["--wait-server-s", f"{(server_after_s or 0.0) + self.join_timeout_s:g}"]
        if role == "server" and target_after_s is not None:  # the server waits for the restarted target
            argv += ["--wait-target-s", f"{target_after_s + self.join_timeout_s:g}"]
        return Role(role, node_id, argv, self.out / "logs" / f"{stem}.log", stats)

    def _restart_after(self, role: str, node_id: int | None) -> float | None:
        """The ``restart_after_s`` of the fault that kills this role, if any."""
        return next((f.restart_after_s for f in self.process_faults
                     if f.names(role, node_id) and f.restart_after_s is not None), None)

    def _spawn(self, role: Role, *, stdout=subprocess.DEVNULL, resume: bool = False, again: bool = False) -> None:
        env = {**os.environ, PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"}
        if self.recording_id is not None:
            env[RECORDING_ID_ENV] = self.recording_id
        with open(role.log_path, "ab" if resume or again else "wb") as log:
            role.proc = subprocess.Popen([*role.argv, *(["--resume"] if resume else [])], stdin=subprocess.DEVNULL,
                                         stdout=stdout, stderr=log, env=env, text=stdout is subprocess.PIPE)
        if not (resume or again):
            self.roles.append(role)

    def _restart(self, role: Role, after_s: float) -> None:
        """Start ``role`` again from its checkpoint (``restart_after_s`` after it was killed)."""
        with self._lock:
            if self._stopping:
                return
            killed = role.proc
            killed.wait()
            if role.role == "server":  # the launcher reads its endpoint, readiness and status lines
                self._spawn(role, resume=True, stdout=subprocess.PIPE)
                self._read(role)
            elif role.role == "router":  # a host's router keeps no state: it starts again as it started
                self._spawn(role, again=True)
            else:
                self._spawn(role, resume=True)
            role.restart_pending = False
            role.earlier.append({"pid": killed.pid, "exit_code": killed.returncode, "replaced_by": role.proc.pid})
            self._fault_log(f"{after_s:g} s later: restarted {role.label}"
                            + ("" if role.role == "router" else " from its checkpoint"))

    def start(self) -> None:
        """Start every role at once (their imports overlap the server's); clients retry until it listens.

        A ``:0`` port in the listen endpoint is replaced by a free port picked here, so the
        clients can be told it up front; if another process takes that port first, the
        server fails to listen and the whole start is retried with a new port.
        """
        if self.hosts is not None:
            self._start_hosts(self.hosts)
            return
        for attempt in range(3):
            endpoint = _with_free_port(self.listen)
            self.server_out = ServerOutput()
            server = self._role("server", None, "server", [
                "--out", str(self.out), "--listen", endpoint, "--status", *self.config_argv,
            ])
            self._spawn(server, stdout=subprocess.PIPE)
            self._read(server)
            connect = ["--connect", _connectable(endpoint), "--link", member_link(len(self.searcher_ids))]
            self._spawn(self._role("target", None, "target", connect))
            for sid in self.searcher_ids:
                self._spawn(self._role("searcher", sid, "searcher", [*connect, "--id", str(sid)]))
            if self.server_out.started.wait(self.join_timeout_s) and self.server_out.endpoint is not None:
                return
            if server.proc.poll() is None or attempt == 2 or endpoint == self.listen:
                raise RunError(f"the server did not start listening on {endpoint} ({self.tail(server)})")
            self.stop(grace_s=2.0)  # the port was taken meanwhile: try another
            self.roles, self._stopping = [], False

    def _start_hosts(self, hosts: Hosts) -> None:
        """Every role on its host at once: the server (its host's router), one ``mts router`` per other host
        linked to the server's and to the routers before it, each member a client of its host's router."""
        home = hosts.server
        server = self._role("server", None, "server", ["--out", str(self.out), "--listen", home.listen, "--status",
                                                       *self.config_argv], prefix=home.exec)
        self._spawn(server, stdout=subprocess.PIPE)
        self._read(server)
        for k, host in enumerate(hosts.routers):
            self._spawn(self._router(host, [home.listen, *(h.listen for h in hosts.routers[:k])]))

        def member(role: str, node_id: int | None, host: Host) -> None:
            connect = ["--connect", _connectable(host.listen), "--link", "client"]
            self._spawn(self._role(role, node_id, role, [*connect, *([] if node_id is None else ["--id", str(node_id)])],
                                   prefix=host.exec))

        member("target", None, hosts.target)
        for sid in self.searcher_ids:
            member("searcher", sid, hosts.of_searcher(sid))
        if not (self.server_out.started.wait(self.join_timeout_s) and self.server_out.endpoint is not None):
            raise RunError(f"the server did not start listening on {home.listen} ({self.tail(server)})")

    def _router(self, host: Host, connect: list[str]) -> Role:
        """The ``mts router`` of ``host``, linked to the routers at ``connect``."""
        argv = [*host.exec, sys.executable, "-m", "common.cli", "router", "--name", host.name, "--listen", host.listen,
                *(item for c in connect for item in ("--connect", c)), "--log-level", self.log_level]
        if self.secure is not None:
            argv += ["--secure", self.secure]
        return Role("router", None, argv, self.out / "logs" / f"router-{host.name}.log",
                    self.out / "logs" / f"router-{host.name}.stats.json", host=host.name)

    def _read(self, server: Role) -> None:
        threading.Thread(target=_read_server, args=(server.proc.stdout, self.server_out, self._on_step),
                         daemon=True).start()

    def _on_step(self, t: int) -> None:
        """Process faults of ``--faults`` (``[[process]]``), applied when the server reports step ``t``."""
        self.schedule.step(t, self)

    def _fault_log(self, line: str) -> None:
        self.fault_log.append(line)
        log.debug("%s", line)

    def _victim(self, fault: Fault) -> Role | None:
        return next((r for r in self.roles if r.label == fault.of), None)

    def _timer(self, after_s: float, action: Callable, *args) -> None:
        """``action(*args)`` ``after_s`` from now, unless :meth:`stop` cancels it first."""
        timer = threading.Timer(after_s, action, args=args)
        timer.daemon = True
        self._timers.append(timer)
        timer.start()

    # the schedule's executor (common.runtime.schedule.Executor): signals to the processes
    def can_take(self, fault: Fault) -> bool:
        role = self._victim(fault)
        return role is not None and role.proc.poll() is None

    def begin(self, fault: Fault, t: int) -> None:
        role = self._victim(fault)
        if fault.kind == "kill":
            after_s = fault.seconds
            role.restart_pending = after_s is not None  # before the kill: wait() must not end the run
            role.killed_for_good = after_s is None and role.role == "searcher"
            role.proc.send_signal(signal.SIGKILL)
            self._fault_log(f"step {t}: SIGKILL {role.label}")
            if after_s is not None:
                self._timer(after_s, self._restart, role, after_s)
        elif fault.kind == "stall":
            self._stall(role, fault.seconds)
            self._fault_log(f"step {t}: {role.label} stalls {fault.seconds * 1000:g} ms every step from here")
        elif fault.kind == "pause":
            role.proc.send_signal(signal.SIGSTOP)
            self._fault_log(f"step {t}: SIGSTOP {role.label}")
        else:  # partition
            role.proc.send_signal(signal.SIGUSR1)
            self._fault_log(f"step {t}: cut {role.label} off from everyone for {fault.seconds * 1000:g} ms")
            self._timer(fault.seconds, _signal, role.proc, signal.SIGUSR2)

    def again(self, fault: Fault, t: int) -> None:
        self._stall(self._victim(fault), fault.seconds)

    def counts_from(self, fault: Fault, t: int) -> int:
        return fault.at_step  # a pause's steps count from the step it was planned for

    def end(self, fault: Fault, t: int) -> None:
        role = self._victim(fault)
        role.proc.send_signal(signal.SIGCONT)
        self._fault_log(f"step {t}: SIGCONT {role.label}")

    def _stall(self, role: Role, seconds: float) -> None:
        """A slow role: SIGSTOP now, SIGCONT ``seconds`` later (once per server status line, i.e. per step)."""
        proc = role.proc
        with self._lock:
            if self._stopping:
                return
            try:
                proc.send_signal(signal.SIGSTOP)
            except ProcessLookupError:
                return
            self._timer(seconds, _resume, proc)  # stop() cancels it and sends SIGCONT itself

    def tail(self, role: Role, lines: int = 3) -> str:
        try:
            text = role.log_path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
        except OSError:
            text = []
        return " | ".join(text[-lines:]) or "no output"

    def wait(self, on_status: Callable[[], None] | None = None) -> None:
        """Wait for the server; then give the others ``STOP_GRACE_S`` to exit, then stop them."""
        server = self.roles[0]
        while server.proc.poll() is None or server.restart_pending:  # (a killed server to restart: wait)
            if on_status is not None:
                on_status()
            try:
                server.proc.wait(timeout=0.25)  # launcher only: refresh the status line
                if server.restart_pending:
                    time.sleep(0.05)  # killed, not yet started again
            except subprocess.TimeoutExpired:
                pass
        # a server that failed told the members to stop, if it could (a killed one could not, and the members
        # wait for it to come back): they need not be given long
        give_up = time.monotonic() + (STOP_GRACE_S if server.proc.returncode == 0 else FAILED_SERVER_GRACE_S)
        with self.server_out.lock:
            members = set(self.server_out.status.get("members", ()))
        for role in self.roles[1:]:
            if role.earlier and role.role == "searcher" and role.id not in members and server.proc.poll() == 0:
                continue  # restarted and not back in the run when it ended: no Stop reaches it (stop() ends it)
            if role.role == "router":
                continue  # a host's router runs until stopped (stop() ends it, after the members)
            try:
                role.proc.wait(timeout=max(0.1, give_up - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        self.stop()

    def stop(self, *, grace_s: float = STOP_GRACE_S) -> None:
        """SIGTERM every role still running, SIGKILL what is left after ``grace_s``; reap all."""
        with self._lock:  # no restart from now on
            self._stopping = True
            for timer in self._timers:
                timer.cancel()
            ended = bool(self.roles) and self.roles[0].proc.poll() == 0  # the server finished the run
            for role in self.roles:
                if ended and (role.restart_pending or (role.earlier and role.proc.poll() is None)):
                    role.restart_overtaken = True
                role.restart_pending = False
        for role in self.roles:
            if role.proc.poll() is None:
                try:
                    role.proc.send_signal(signal.SIGTERM)
                    role.proc.send_signal(signal.SIGCONT)  # a paused role must run to stop
                except ProcessLookupError:
                    pass
        give_up = time.monotonic() + grace_s
        for role in self.roles:
            try:
                role.proc.wait(timeout=max(0.1, give_up - time.monotonic()))
            except subprocess.TimeoutExpired:
                role.proc.kill()
                role.proc.wait()
            role.exit_code = role.proc.returncode

    def processes(self) -> list[dict]:
        """One entry per process started (a restarted role's killed incarnations name their successor)."""
        return [{"role": r.role, "id": r.id, **entry} for r in self.roles
                for entry in [*r.earlier, {"pid": r.proc.pid, "exit_code": r.proc.poll(),
                                           **({"host": r.host} if r.host else {}),
                                           **({"restart_overtaken": True} if r.restart_overtaken else {}),
                                           **({"killed_for_good": True} if r.killed_for_good else {})}]]

    def failed(self) -> list[Role]:
        """The roles that exited non-zero, but for those whose planned restart the run's end overtook and the
        searchers the faults file killed for good (a run that survived its faults has not failed: the server's
        exit code says whether it did)."""
        return [r for r in self.roles if r.proc.poll() != 0 and not r.restart_overtaken
                and not (r.killed_for_good and r.proc.returncode == -signal.SIGKILL)]

    def role_stats(self) -> list[dict]:
        out = []
        for role in self.roles:
            try:
                out.append(json.loads(role.stats_path.read_text(encoding="utf-8")))
            except (OSError, json.JSONDecodeError):
                continue
        return out

"""Real container faults under docker compose (``mts compose``): the run, and the docker executor of its faults.

``mts compose --out DIR --faults FILE.toml`` writes ``DIR/compose.yaml``
(:func:`common.runtime.compose.swarm_text`). :class:`ComposeRun` brings the project up (``docker-compose -p
<project> up -d``), follows the server container's stdout (one ``status {json}`` line per step,
:func:`common.runtime.lineproto.parse`) and executes the ``[[container]]`` entries' schedule
(:mod:`common.runtime.schedule`): when the server reports the step a fault names, it applies the fault to the
container itself:

- ``kill_at_step``: ``docker kill`` (SIGKILL to the container), and with ``restart_after_s`` a
  ``docker start`` that many seconds later (the container resumes from its checkpoint);
- ``pause_at_step`` + ``pause_steps``: ``docker pause`` (the cgroup freezer), ``docker unpause`` once the
  server has done ``pause_steps`` more steps;
- ``disconnect_at_step`` + ``disconnect_steps``: ``docker network disconnect`` from the project's
  network, ``docker network connect`` (with the same IP address and the service's name) once the server
  has done ``disconnect_steps`` more steps.

A killed container is started again by this module, not by a restart policy: on Docker Engine 20.10 a
``docker kill`` marks the container as stopped by hand, and every restart policy (``on-failure``,
``always``, ``unless-stopped``) then leaves it stopped (measured; the same container killed by a SIGKILL
from outside the engine is restarted). The services have ``restart: "no"``, so a role that fails stays
failed and its exit code counts. See docs/faults.md, "Container faults (docker compose)".
"""

from __future__ import annotations

import ipaddress
import math
import secrets
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from common.contract.faultsfile import ContainerFault, service_names
from common.errors import ConfigError, RunError
from common.runtime import lineproto
from common.runtime.compose import Swarm, swarm_text
from common.runtime.schedule import Fault, container_schedule

MAX_SEARCHERS = 240  # the containers' fixed addresses: .10 on in the project's /24
# what a container started again needs before its role is back (docker start, Python and the kernels loaded,
# the zenoh session, the join), on top of restart_after_s and network.join_timeout_ms: the peers' waits
CONTAINER_START_S = 30.0
# A pause's or a cut's steps count from the last status line read this long after its docker call returned: the
# server ran on while the call was under way, and its status lines of those steps were still on their way here
SETTLE_S = 0.2
STOP_GRACE_S = 15.0  # after the server's exit, how long the members get to exit by themselves
DOCKER_TIMEOUT_S = 120.0  # one docker CLI call (a loaded machine: seconds, not minutes)
IMAGE_HINT = "bash docker/build.sh builds it (MTS_IMAGE={image} bash docker/build.sh for that tag)"


class ComposeFailed(RunError):
    """The project could not be brought up (a one-line reason): the run failed, exit code 1."""


# ---------------------------------------------------------------- docker
def compose_command() -> list[str] | None:
    """``docker-compose`` (v1) if installed, else ``docker compose`` (v2) if it answers, else None."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True,
                                                 timeout=DOCKER_TIMEOUT_S).returncode == 0:
        return ["docker", "compose"]
    return None


def check_docker(image: str) -> list[str]:
    """The compose command, once a Docker engine answers and ``image`` is there; else a :class:`ConfigError`."""
    if shutil.which("docker") is None:
        raise ConfigError("no docker command on this machine: mts compose needs a Docker engine and docker-compose")
    info = subprocess.run(["docker", "info", "--format", "{{.ServerVersion}}"], capture_output=True, text=True,
                          timeout=DOCKER_TIMEOUT_S)
    if info.returncode != 0:
        why = (info.stderr.strip().splitlines() or ["no answer"])[-1]
        raise ConfigError(f"no Docker engine answers `docker info` ({why[:160]})")
    compose = compose_command()
    if compose is None:
        raise ConfigError("neither docker-compose nor `docker compose` is installed: mts compose needs one")
    if subprocess.run(["docker", "image", "inspect", image], capture_output=True,
                      timeout=DOCKER_TIMEOUT_S).returncode != 0:
        raise ConfigError(f"no Docker image {image}: {IMAGE_HINT.format(image=image)}")
    return compose


def free_subnet() -> str:
    """A /24 in 10.200.0.0/13 that no Docker network of this engine uses (a project network has its own)."""
    names = subprocess.run(["docker", "network", "ls", "-q"], capture_output=True, text=True,
                           timeout=DOCKER_TIMEOUT_S).stdout.split()
    used = []
    if names:
        inspect = subprocess.run(["docker", "network", "inspect", "-f",
                                  "{{range .IPAM.Config}}{{.Subnet}} {{end}}", *names],
                                 capture_output=True, text=True, timeout=DOCKER_TIMEOUT_S)
        for word in inspect.stdout.split():
            try:
                used.append(ipaddress.ip_network(word, strict=False))
            except ValueError:
                continue
    for _ in range(64):
        candidate = ipaddress.ip_network(f"10.{200 + secrets.randbelow(8)}.{secrets.randbelow(256)}.0/24")
        if not any(candidate.overlaps(u) for u in used if u.version == 4):
            return str(candidate)
    raise ComposeFailed("no free /24 in 10.200.0.0/13 for the project's network (see docker network ls)")


def _docker(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["docker", *args], capture_output=True, text=True, timeout=DOCKER_TIMEOUT_S,
                          stdin=subprocess.DEVNULL)


def _why(done: subprocess.CompletedProcess) -> str:
    return (done.stderr.strip().splitlines() or done.stdout.strip().splitlines() or ["no output"])[-1][:200]


# ---------------------------------------------------------------- the run
@dataclass
class Container:
    """One service's container across its incarnations (a killed one started again is the same container)."""

    service: str
    name: str
    earlier_exit_codes: list[int] = field(default_factory=list)  # of the incarnations a kill ended
    restart_at: float | None = None  # monotonic time of a planned docker start
    killed_exit_code: int | None = None  # the exit code of the incarnation a kill ended, read while it waits
    killed_s: float | None = None  # monotonic time of the kill a planned docker start follows
    paused: bool = False
    cut: bool = False  # disconnected from the project's network
    exit_code: int | None = None  # the last incarnation's, once the run is over
    overtaken: bool = False  # the run's end overtook its fault's end (a planned restart, an unpause, a connect)
    killed_for_good: bool = False  # a searcher killed with no restart planned: the run goes on without it


class ComposeRun:
    """Write the compose file, bring the project up, apply the container faults at their steps, wait for the
    server, tear it down.

    ``say(line)`` prints a line of progress (a fault applied); ``status(t)`` shows the step. :meth:`run`
    returns once the project is down (also after an error or Ctrl-C: :meth:`down` runs in ``finally``).
    """

    def __init__(self, swarm: Swarm, compose_file: Path, faults: Sequence[ContainerFault], *, compose: list[str],
                 say: Callable[[str], None] = print, status: Callable[[int], None] | None = None):
        self.swarm = swarm
        self.compose_file = compose_file
        self.compose = [*compose, "-p", swarm.project, "-f", str(compose_file)]
        self.schedule = container_schedule(faults)  # executed by this run's docker calls
        self._took_hold_s: dict[int, float] = {}  # a pause or a disconnection -> when its docker call returned
        self.say = say
        self.status = status
        self.containers = {s: Container(s, swarm.container(s)) for s in service_names(swarm.searcher_ids)}
        self.fault_log: list[str] = []
        self.t = -1  # the last step the server reported
        self.members: set[str] = set()  # the searcher services in the run at its last status line
        self.first_step_at: float | None = None
        self.t_up: float | None = None
        self._changed = threading.Event()
        self._lock = threading.Lock()
        self._generation = 0  # server incarnations started (the follower follows each)
        self._stopped_generation = -1  # the incarnation whose stdout the follower saw end
        self._following_done = threading.Event()
        self._follower: threading.Thread | None = None

    # ------------------------------------------------------------ compose
    def up(self) -> None:
        """Write the compose file and bring the project up (with another subnet if another network took this
        one meanwhile); then follow the server's stdout."""
        for attempt in range(3):
            self.swarm.subnet = free_subnet()
            self.compose_file.write_text(swarm_text(self.swarm), encoding="utf-8")
            done = subprocess.run([*self.compose, "up", "-d", "--no-color"], capture_output=True, text=True,
                                  timeout=600, stdin=subprocess.DEVNULL)
            if done.returncode == 0:
                break
            if "overlap" not in done.stderr or attempt == 2:
                raise ComposeFailed(f"docker-compose up failed: {_why(done)}")
            subprocess.run([*self.compose, "down", "-v"], capture_output=True, timeout=600, stdin=subprocess.DEVNULL)
        self.t_up = time.monotonic()
        self._follower = threading.Thread(target=self._follow, name="server-stdout", daemon=True)
        self._follower.start()

    def down(self) -> None:
        """``down -v``: the containers, the network and the checkpoints' volume go (the folder stays)."""
        self._following_done.set()
        for c in self.containers.values():  # a paused container cannot be stopped
            if c.paused:
                _docker("unpause", c.name)
        subprocess.run([*self.compose, "down", "-v", "--remove-orphans", "-t", "5"], capture_output=True,
                       timeout=600, stdin=subprocess.DEVNULL)

    # ------------------------------------------------------------ the server's stdout
    def _follow(self) -> None:
        """Read the server container's stdout (every incarnation's, in order) for its status lines."""
        seen = 0
        generation = 0
        server = self.containers["server"].name
        while not self._following_done.is_set():
            proc = subprocess.Popen(["docker", "logs", "-f", server], stdout=subprocess.PIPE,
                                    stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
            n = 0
            for line in proc.stdout:
                n += 1
                if n <= seen:  # an earlier incarnation's line, read again
                    continue
                seen = n
                self._on_line(line)
            proc.wait()
            with self._lock:
                self._stopped_generation = generation
            self._changed.set()
            while not self._following_done.is_set():  # the container stopped: a restart, or the end
                with self._lock:
                    if self._generation > generation:
                        generation = self._generation
                        break
                time.sleep(0.05)

    def _on_line(self, text: str) -> None:
        line = lineproto.parse(text)
        if line is None or line.word != "status":
            return
        try:
            t, members = int(line.status["t"]), {f"searcher-{int(i)}" for i in line.status.get("members", ())}
        except (ValueError, KeyError, TypeError):
            return
        with self._lock:
            if t >= self.t:
                self.members = members
            self.t = max(self.t, t)
            if self.first_step_at is None:
                self.first_step_at = time.monotonic()
        self._changed.set()

    def _server_over(self) -> bool:
        """The server container stopped and no restart of it is planned."""
        server = self.containers["server"]
        with self._lock:
            stopped = self._stopped_generation == self._generation
        return stopped and server.restart_at is None

    # ------------------------------------------------------------ faults
    def _log(self, line: str) -> None:
        self.fault_log.append(line)
        self.say(line)

    def apply_due(self, t: int) -> None:
        """Apply what is due at step ``t`` and now: the faults' starts, their ends, the planned restarts."""
        self.schedule.step(t, self)
        now = time.monotonic()
        for c in self.containers.values():
            if c.restart_at is not None and now >= c.restart_at:
                self._restart(c)

    # the schedule's executor (common.runtime.schedule.Executor): docker calls on the containers
    def can_take(self, fault: Fault) -> bool:
        return True  # a call that fails is logged

    def begin(self, fault: Fault, t: int) -> None:
        c = self.containers[fault.of]
        if fault.kind == "kill":
            after_s = fault.seconds
            if after_s is not None:
                c.restart_at = math.inf  # before the kill: the run must not look over meanwhile
            done = _docker("kill", c.name)
            if done.returncode != 0:
                c.restart_at = None
                self._log(f"step {t}: docker kill {c.service} failed: {_why(done)}")
                return
            self._log(f"step {t}: docker kill {c.service}")
            c.killed_for_good = after_s is None and c.service.startswith("searcher-")
            if after_s is not None:
                c.restart_at = time.monotonic() + after_s
                c.killed_s = time.monotonic()
                # its exit code now, while the restart waits out restart_after_s (not before the docker start)
                code = _docker("wait", c.name).stdout.strip()
                c.killed_exit_code = int(code) if code.lstrip("-").isdigit() else -1
            return
        if fault.kind == "pause":
            done, what = _docker("pause", c.name), "docker pause"
        else:
            done, what = _docker("network", "disconnect", self.swarm.network, c.name), "docker network disconnect"
        if done.returncode != 0:
            self._log(f"step {t}: {what} {c.service} failed: {_why(done)}")
            return
        if fault.kind == "pause":
            c.paused = True
        else:
            c.cut = True
        self._took_hold_s[fault.n] = time.monotonic()
        self._log(f"step {t}: {what} {c.service}")

    def again(self, fault: Fault, t: int) -> None:
        raise AssertionError("no container fault repeats")

    def counts_from(self, fault: Fault, t: int) -> int | None:
        """A pause's or a cut's steps count from the first step read ``SETTLE_S`` after it took hold."""
        took_hold_s = self._took_hold_s.get(fault.n)
        return t if took_hold_s is not None and time.monotonic() >= took_hold_s + SETTLE_S else None

    def end(self, fault: Fault, t: int) -> None:
        c = self.containers[fault.of]
        if fault.kind == "pause":
            done, what = _docker("unpause", c.name), "docker unpause"
            c.paused = c.paused and done.returncode != 0
        else:
            done = _docker("network", "connect", "--ip", self.swarm.address(c.service), "--alias", c.service,
                           self.swarm.network, c.name)
            what = "docker network connect"
            c.cut = c.cut and done.returncode != 0
        lasted = time.monotonic() - self._took_hold_s[fault.n]
        if done.returncode != 0:
            self._log(f"step {t}: {what} {c.service} failed: {_why(done)}")
        else:
            self._log(f"step {t}: {what} {c.service} ({lasted:.2f} s after the {fault.kind})")

    def _restart(self, c: Container) -> None:
        c.restart_at = None
        started_s = time.monotonic()
        done = _docker("start", c.name)
        if done.returncode != 0:
            self._log(f"docker start {c.service} failed: {_why(done)}")
            return
        c.earlier_exit_codes.append(-1 if c.killed_exit_code is None else c.killed_exit_code)
        if c.service == "server":
            with self._lock:
                self._generation += 1
        self._log(f"{started_s - c.killed_s:.1f} s after the kill: docker start {c.service} "
                  f"(it resumes from its checkpoint)")

    # ------------------------------------------------------------ the run
    def run(self) -> None:
        """Up, the faults at their steps until the server's container has stopped for good, the members'
        exits, down. Raises :class:`ComposeFailed` if the project cannot be brought up."""
        try:
            self.up()
            while not self._server_over():
                with self._lock:
                    t = self.t
                self.apply_due(t)
                if self.status is not None:
                    self.status(t)
                self._changed.wait(0.05)
                self._changed.clear()
            self._finish()
        finally:
            self.collect_logs()
            self.down()

    def _finish(self) -> None:
        """The server is over: the faults still under way end (they were overtaken), the members get
        ``STOP_GRACE_S`` to exit, then are stopped; every container's last exit code is read."""
        under_way = self.schedule.under_way()
        for fault in self.schedule.faults:
            c = self.containers[fault.of]
            if c.restart_at is not None:
                c.restart_at, c.overtaken = None, True
                self._log(f"the run ended before the planned docker start of {c.service}")
            if fault in under_way and fault.n in self._took_hold_s:  # paused or cut off still: undone now
                self.schedule.mark_ended(fault)
                c.overtaken = True
                self.end(fault, self.t)
            if not self.schedule.begun(fault):
                self._log(f"not applied: the run ended at step {self.t}, before the {fault.kind} of "
                          f"{c.service} at step {fault.at_step}")
        # a searcher started again and not back in the run when it ended: no Stop reaches it, do not wait for it
        begun = [f for f in self.schedule.faults if self.schedule.begun(f)]
        unjoined = {f.of for f in begun if f.kind == "kill" and f.of.startswith("searcher-")} - self.members
        give_up = time.monotonic() + STOP_GRACE_S
        running = self._running()
        while running - unjoined and time.monotonic() < give_up:
            time.sleep(0.25)
            running = self._running()
        faulty = {f.of for f in begun}
        for c in self.containers.values():
            if c.service in running:
                # started again, or paused or cut off, and not back (still joining, or reconnecting) when the
                # run ended: its fault's effects outlasted the run, which survived it
                c.overtaken = c.overtaken or c.service in faulty
                _docker("stop", "-t", "5", c.name)
            code = _docker("inspect", "-f", "{{.State.ExitCode}}", c.name).stdout.strip()
            c.exit_code = int(code) if code.lstrip("-").isdigit() else None

    def _running(self) -> set[str]:
        names = [c.name for c in self.containers.values()]
        done = _docker("inspect", "-f", "{{.Name}} {{.State.Running}}", *names)
        running = {line.split()[0].lstrip("/") for line in done.stdout.splitlines() if line.endswith(" true")}
        return {c.service for c in self.containers.values() if c.name in running}

    def collect_logs(self) -> None:
        """Every container's output (all its incarnations, each line with its time) into ``out/logs/<service>.log``."""
        logs = self.swarm.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        for c in self.containers.values():
            done = subprocess.run(["docker", "logs", "--timestamps", c.name], capture_output=True, text=True,
                                  timeout=DOCKER_TIMEOUT_S, stdin=subprocess.DEVNULL)
            if done.returncode == 0:
                (logs / f"{c.service}.log").write_text(done.stdout + done.stderr, encoding="utf-8")

    # ------------------------------------------------------------ the verdict
    def failed(self) -> list[Container]:
        """The containers whose last incarnation did not exit 0, but for those whose fault's end the run's
        end overtook and the searchers killed for good (a run that survived its faults has not failed); the
        server always counts."""
        return [c for c in self.containers.values()
                if c.exit_code != 0 and not (c.overtaken and c.service != "server") and not c.killed_for_good]

    def containers_summary(self) -> list[dict]:
        """``summary.json``'s ``containers``: per service its last exit code and those of the killed incarnations."""
        return [{"service": c.service, "exit_code": c.exit_code, "earlier_exit_codes": c.earlier_exit_codes,
                 **({"overtaken": True} if c.overtaken else {}),
                 **({"killed_for_good": True} if c.killed_for_good else {})} for c in self.containers.values()]


def new_project() -> str:
    """A compose project name no other run uses (lower-case letters and digits, as compose wants)."""
    return f"mtsfaults{secrets.token_hex(4)}"


"""Fixtures for integration tests: real OS processes, real zenoh sessions on loopback, always cleaned up.

Waits are on readiness (a line in a file, a process exit), with generous
timeouts for a loaded 2-core machine; nothing here asserts on time.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proc_groups import stop_groups

# Phase 1 with small settings: seconds per config instead of a minute (the table is cached by config hash).
FAST_TRAINING = ("training.episodes=4", "training.steps=10", "training.belief_points=21")
READY_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 600.0


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """Phase 1 tables go to ``$MTS_CACHE_DIR`` (scripts/test.sh sets it) or a session temp folder."""
    if not os.environ.get("MTS_CACHE_DIR"):
        os.environ["MTS_CACHE_DIR"] = str(tmp_path_factory.mktemp("mts-cache"))
    yield


def fabric_for(names: list[str]):
    """A :class:`common.bench.fabric.Fabric` of hosts ``names``, for a fixture to yield: only making the hosts may
    skip (a ``FabricUnavailable`` from a test's own ``cut()`` or ``counters()`` fails it), and never where
    ``MTS_REQUIRE_NETNS=1`` (``.ci/run`` sets it as root with iproute2): there a machine that cannot make them fails."""
    from common.bench.fabric import Fabric, FabricUnavailable

    try:
        made = Fabric(names).__enter__()
    except FabricUnavailable as exc:
        if os.environ.get("MTS_REQUIRE_NETNS") == "1":
            pytest.fail(f"MTS_REQUIRE_NETNS=1 but {exc}")
        pytest.skip(str(exc))
    try:
        yield made
    finally:
        made.__exit__()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def set_args(*assignments: str) -> list[str]:
    return [item for a in (*FAST_TRAINING, *assignments) for item in ("--set", a)]


def mts(*args: str) -> list[str]:
    return [sys.executable, "-m", "common.cli", *args]


def role(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def wait_for(predicate, *, timeout_s: float = READY_TIMEOUT_S, what: str, procs=()) -> None:
    """Poll ``predicate`` until true; fail naming ``what`` (or a process that died meanwhile)."""
    give_up = time.monotonic() + timeout_s
    while not predicate():
        for p in procs:
            if p.poll() is not None:
                raise AssertionError(f"waiting for {what}: {p.args[2:5]} exited with {p.returncode}")
        if time.monotonic() > give_up:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def count_steps(trace: Path) -> int:
    try:
        with open(trace, encoding="utf-8") as handle:
            return sum(1 for line in handle if line.startswith('{"type":"step"') and line.endswith("\n"))
    except FileNotFoundError:
        return 0


def child_pids(pid: int) -> list[int]:
    """Direct children of ``pid`` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def cmdline(pid: int) -> list[str]:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


def pids_with(marker: str) -> list[int]:
    """Every live process whose command line contains ``marker`` (zombies excluded)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and any(marker in part for part in cmdline(int(entry.name))):
            try:
                state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if state != "Z":
                out.append(int(entry.name))
    return out


class Procs:
    """Processes started by a test; each in its own session so cleanup can kill its whole group."""

    def __init__(self, logs: Path):
        self.logs = logs
        self.started: list[subprocess.Popen] = []

    def start(self, argv: list[str], *, name: str, stdout=subprocess.DEVNULL) -> subprocess.Popen:
        with open(self.logs / f"{name}.log", "wb") as log:
            p = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=stdout, stderr=log, start_new_session=True)
        self.started.append(p)
        return p

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def cleanup(self) -> None:
        stop_groups(self.started)


@pytest.fixture
def procs(tmp_path):
    logs = tmp_path / "proc-logs"
    logs.mkdir()
    p = Procs(logs)
    try:
        yield p
    finally:
        p.cleanup()

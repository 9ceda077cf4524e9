"""``mts router`` on loopback: a host's router meshed with the server's, the roles its clients, the sim's steps.

Real processes over real zenoh: the server listens on a free loopback port, a second
router (``mts router``) links to it, and the target and the searchers are clients of
that router only, so every message between them and the server crosses the mesh link.
In secure mode the router holds its own certificate and the access rules. The
multi-host version, in network namespaces, is ``tests/integration/test_mesh.py``.
"""

from __future__ import annotations

import signal
import subprocess
import time

import pytest

from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import step_lines
from common.net import security
from common.net.session import close_session, open_session
from common.runtime import lineproto

from .conftest import FAST_TRAINING, RUN_TIMEOUT_S, free_port, mts, role, set_args

pytestmark = pytest.mark.integration

ASSIGNMENTS = ("grid=[6,6]", "searchers.count=2", "max_steps=12", "alpha=0.01")


def read_line(p: subprocess.Popen, word: str) -> lineproto.Line:
    """The first protocol line ``word`` on ``p``'s stdout (a line that is none is skipped)."""
    for text in p.stdout:
        line = lineproto.parse(text.decode(errors="replace"))
        if line is not None and line.word == word:
            return line
    raise AssertionError(f"{p.args[2:4]} closed its stdout before a {word!r} line (exit {p.wait()})")


@pytest.mark.parametrize("secure", [False, True], ids=["plain", "secure"])
def test_roles_through_a_host_router_match_sim(secure, procs, tmp_path):
    out, rid, port = tmp_path / "run", "router", free_port()
    proto = "tls" if secure else "tcp"
    sec: list[str] = []
    if secure:
        creds = tmp_path / "creds"
        made = subprocess.run(mts("security", "init", str(creds), "--searchers", "2", "--router", "hostb"),
                              capture_output=True, text=True, timeout=120)
        assert made.returncode == 0, made.stderr
        assert (creds / "router-hostb.pem").is_file() and (creds / "router-hostb.key").is_file()
        sec = ["--secure", str(creds)]
    server = procs.start(role("server", "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}", "--run-id", rid,
                              "--seed", "5", *sec, *set_args(*ASSIGNMENTS)), name="server")
    router = procs.start(mts("router", "--listen", "tcp/127.0.0.1:0", "--connect", f"tcp/127.0.0.1:{port}",
                             "--name", "hostb", *sec), name="router", stdout=subprocess.PIPE)
    listening = read_line(router, "listening")
    (locator,) = listening.locators  # the actual port, not 0
    assert locator.startswith(f"{proto}/127.0.0.1:") and not locator.endswith(":0")
    read_line(router, "ready")  # linked to the server's router
    link = ["--connect", locator, "--link", "client", "--run-id", rid, *sec]
    members = [procs.start(role("target", *link), name="target")]
    members += [procs.start(role("searcher", *link, "--id", str(k)), name=f"searcher{k}") for k in range(2)]
    assert server.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log("server")
    for p, name in zip(members, ("target", "searcher0", "searcher1")):
        assert p.wait(timeout=60) == 0, procs.log(name)
    router.send_signal(signal.SIGTERM)
    assert router.wait(timeout=30) == 0, procs.log("router")
    assert "linked to router" in procs.log("router")
    sim_out = tmp_path / "sim"
    sim_out.mkdir()
    run_sim(configfile.load(None, overrides=[*FAST_TRAINING, *ASSIGNMENTS], seed=5), sim_out)
    lines = step_lines(out / "trace.jsonl")
    assert len(lines) == 12 and lines == step_lines(sim_out / "trace.jsonl")


def test_router_refuses_a_bad_name_or_missing_credentials(tmp_path):
    bad = subprocess.run(mts("router", "--name", "a/b", "--listen", "tcp/127.0.0.1:0"), capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        "mts router: invalid router name 'a/b': 1 to 63 letters, digits, - or _"]
    creds = tmp_path / "creds"
    assert subprocess.run(mts("security", "init", str(creds), "--searchers", "1"), capture_output=True,
                          timeout=120).returncode == 0
    missing = subprocess.run(mts("router", "--name", "hostc", "--secure", str(creds), "--listen", "tcp/127.0.0.1:0"),
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "no credentials for router-hostc" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1


def test_each_router_enforces_the_rules_on_its_own_clients(procs, tmp_path):
    """Two secure routers, a and b, linked. A client with the server's certificate on a publishes searcher 0's and
    searcher 1's beliefs and subscribes to every report; a client with searcher 0's certificate on b subscribes to
    both beliefs and puts its own report and a forged one of searcher 1. Router b lets in only what searcher 0 may
    do: its own belief reaches it across the mesh, searcher 1's does not, and only its own report reaches a."""
    creds = tmp_path / "creds"
    made = subprocess.run(mts("security", "init", str(creds), "--searchers", "2", "--router", "a", "--router", "b"),
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    port_a = free_port()
    router_a = procs.start(mts("router", "--name", "a", "--listen", f"tcp/127.0.0.1:{port_a}", "--secure", str(creds)),
                           name="router-a", stdout=subprocess.PIPE)
    (at_a,) = read_line(router_a, "listening").locators
    router_b = procs.start(mts("router", "--name", "b", "--listen", "tcp/127.0.0.1:0", "--connect",
                               f"tcp/127.0.0.1:{port_a}", "--secure", str(creds)), name="router-b",
                           stdout=subprocess.PIPE)
    (at_b,) = read_line(router_b, "listening").locators
    read_line(router_b, "ready")
    root = "mts/v2/acl"
    server = open_session(mode="client", connect=[at_a], retry_s=30,
                          options=security.zenoh_options(creds, role="server"))
    member = open_session(mode="client", connect=[at_b], retry_s=30,
                          options=security.zenoh_options(creds, role="searcher", node_id=0))
    got_beliefs, got_reports = [], []
    try:
        for sid in (0, 1):
            member.declare_subscriber(f"{root}/server/belief/searcher/{sid}",
                                      lambda s: got_beliefs.append(str(s.key_expr)))
        server.declare_subscriber(f"{root}/searcher/*/report", lambda s: got_reports.append(str(s.key_expr)))
        give_up = time.monotonic() + 60
        while (not got_beliefs or not got_reports) and time.monotonic() < give_up:  # until the routes are there
            for sid in (0, 1):
                server.put(f"{root}/server/belief/searcher/{sid}", b"b")
                member.put(f"{root}/searcher/{sid}/report", b"r")
            time.sleep(0.1)
        time.sleep(0.5)  # what else is on its way
    finally:
        close_session(member)
        close_session(server)
    assert set(got_beliefs) == {f"{root}/server/belief/searcher/0"}
    assert set(got_reports) == {f"{root}/searcher/0/report"}
    for router in (router_a, router_b):
        router.send_signal(signal.SIGTERM)
        assert router.wait(timeout=30) == 0

"""Across hosts, for real: the server on one network host, the target and searchers on another.

Two Linux network namespaces joined by a switch (``common/bench/fabric.py``: their own
interfaces, addresses, routes and loopbacks: two hosts as far as zenoh can tell). Skipped
only where network namespaces cannot be made (no root, no iproute2), and like the docker
tests never where ``MTS_REQUIRE_NETNS=1`` (``.ci/run`` sets it as root with iproute2):
there a machine that cannot make them fails the test.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import step_lines

from .conftest import FAST_TRAINING, RUN_TIMEOUT_S, fabric_for, role, set_args, wait_for

pytestmark = pytest.mark.integration

ASSIGNMENTS = ("grid=[6,6]", "searchers.count=2", "max_steps=30", "alpha=0.01")


@pytest.fixture
def two_hosts():
    """``(exec_a, exec_b, address_a)``: command prefixes that run in host A or B, and A's address."""
    for fabric in fabric_for(["a", "b"]):
        a, b = fabric.hosts
        yield list(a.exec), list(b.exec), a.address


PROBE = """
import socket, sys
for host in sys.argv[1:]:
    try:
        socket.create_connection((host, 7447), timeout=5).close()
        print(host, "open")
    except OSError as exc:
        print(host, type(exc).__name__)
"""


def test_roles_on_two_hosts_match_sim(two_hosts, procs, tmp_path):
    """The README's two-host example: mts-server --listen on host A's address; the target and the
    searchers on host B --connect to it (clients of its router); the same steps as the sim."""
    on_a, on_b, address = two_hosts
    out, rid = tmp_path / "run", "hosts"
    server = procs.start([*on_a, *role("server", "--out", str(out), "--listen", f"tcp/{address}:7447", "--run-id",
                                       rid, "--seed", "3", *set_args(*ASSIGNMENTS))], name="server")

    def seen_from_b() -> list[str]:
        probe = subprocess.run([*on_b, sys.executable, "-c", PROBE, "127.0.0.1", address], capture_output=True,
                               text=True, timeout=30)
        return probe.stdout.splitlines()

    wait_for(lambda: seen_from_b()[1:] == [f"{address} open"], what="the server listening on host A", procs=[server])
    # from host B the server is only at A's address, over the veth link: not on B's own loopback
    assert seen_from_b() == ["127.0.0.1 ConnectionRefusedError", f"{address} open"]
    members = [procs.start([*on_b, *role("target", "--connect", f"tcp/{address}:7447", "--run-id", rid)],
                           name="target")]
    members += [procs.start([*on_b, *role("searcher", "--connect", f"tcp/{address}:7447", "--run-id", rid,
                                          "--id", str(k))], name=f"searcher{k}") for k in range(2)]
    assert server.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log("server")
    for p, name in zip(members, ("target", "searcher0", "searcher1")):
        assert p.wait(timeout=60) == 0, procs.log(name)
    sim_out = tmp_path / "sim"
    sim_out.mkdir()
    run_sim(configfile.load(None, overrides=[*FAST_TRAINING, *ASSIGNMENTS], seed=3), sim_out)
    lines = step_lines(out / "trace.jsonl")
    assert len(lines) == 30 and lines == step_lines(sim_out / "trace.jsonl")

"""``mts compose --hosts``: a compose file per host, a router per host, brought up by real ``docker compose``.

Two "hosts" are two compose projects, each on its own docker network. They meet only where two machines
would: host b's router links to the server's port published at the docker host's address (the hosts
file's), and each host's roles are clients of their own router. The trace must equal ``mts sim``'s.
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import subprocess
import sys

import pytest

from common.contract.trace import read_trace, step_lines

from .conftest import REPO, compose_cmd, sim_step_lines

pytestmark = pytest.mark.docker

# alpha 1e-6: no detection, so the run lasts its 100 steps (its mesh link must be up long enough to be logged)
SETTINGS = ["--set", "grid=[5,5]", "--set", "max_steps=100", "--set", "alpha=1e-6", "--set", "searcher_policy=greedy",
            "--set", "searchers.count=3"]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("0.0.0.0", 0))
        return sock.getsockname()[1]


def _docker_host() -> str:
    """The docker host's address on its default bridge: its gateway (the subnet's first address if not named)."""
    config = subprocess.run(["docker", "network", "inspect", "bridge", "-f", "{{json .IPAM.Config}}"],
                            capture_output=True, text=True, check=True, timeout=60).stdout
    first = json.loads(config)[0]
    return first.get("Gateway") or str(ipaddress.ip_network(first["Subnet"]).network_address + 1)


def test_two_hosts_under_compose_equal_sim(image, tmp_path):
    gateway = _docker_host()
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(f'[[host]]\nname = "a"\nlisten = "tcp/{gateway}:{_free_port()}"\nserver = true\nsearchers = [0]\n'
                     f'[[host]]\nname = "b"\nlisten = "tcp/{gateway}:{_free_port()}"\nsearchers = [1, 2]\n')
    out = tmp_path / "run"
    wrote = subprocess.run([sys.executable, "-m", "common.cli", "compose", "--hosts", str(hosts), "--out", str(out),
                            "--image", image, "--no-record", "--seed", "4", *SETTINGS],
                           capture_output=True, text=True, timeout=600, cwd=REPO)
    assert wrote.returncode == 0, wrote.stderr
    projects = dict(re.findall(r"^on (\w+): docker-compose -p (\S+) ", wrote.stdout, re.M))
    assert sorted(projects) == ["a", "b"] and sorted(p.name for p in out.glob("*.yaml")) == ["a.yaml", "b.yaml"]
    base = {name: compose_cmd() + ["-p", project, "-f", str(out / f"{name}.yaml")] for name, project in projects.items()}
    server = f"{projects['a']}-server"
    logs = {}
    try:
        for name in ("b", "a"):  # host b's router waits for the server: the mesh link is retried
            up = subprocess.run(base[name] + ["up", "-d"], capture_output=True, text=True, timeout=300)
            assert up.returncode == 0, f"{name}: {up.stderr[-3000:]}"
        waited = subprocess.run(["docker", "wait", server], capture_output=True, text=True, timeout=600)
        for name in ("a", "b"):
            logs[name] = subprocess.run(base[name] + ["logs", "--no-color"], capture_output=True, text=True,
                                        timeout=120).stdout
        assert waited.stdout.strip() == "0", logs["a"][-3000:]
        for name, container in (("b", f"{projects['b']}-searcher-1"), ("a", f"{projects['a']}-searcher-0")):
            done = subprocess.run(["docker", "wait", container], capture_output=True, text=True, timeout=120)
            assert done.stdout.strip() == "0", logs[name][-3000:]
    finally:
        for name in ("a", "b"):
            subprocess.run(base[name] + ["down", "-v", "--remove-orphans"], capture_output=True, timeout=300)
    assert "linked to router" in logs["b"], logs["b"][-3000:]  # b's router to the server, at its published port
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == end["steps"] > 0
    for sid in (0, 1, 2):  # every searcher a client of its own host's router
        assert json.loads((out / "logs" / f"searcher-{sid}.stats.json").read_text())["zenoh_mode"] == "client"
    assert step_lines(out / "trace.jsonl") == sim_step_lines(tmp_path / "sim", seed=4, settings=SETTINGS)

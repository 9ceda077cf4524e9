"""Many hosts, for real: three network namespaces, a router in each, the server in one, the team over the others.

``mts run --hosts FILE`` with each host's processes run by ``ip netns exec`` (the hosts of
``common/bench/fabric.py``: one veth link each to a switch). The trace is ``mts sim``'s byte
for byte. The switch's port counters show where coverage travels: host A holds the server
and the target, hosts B and C the searchers, so every belief, report and sense message
crosses A's link whatever the placement, and the traffic between B and C is
``(B + C - A) / 2``. Placed by position (neighbours on one host), B and C exchange
little; placed alternately (neighbours on the other host), every coverage message
crosses. Skipped only where network namespaces cannot be made, and never where
``MTS_REQUIRE_NETNS=1`` (as ``tests/integration/test_hosts.py``).
"""

from __future__ import annotations

import json
import os
import subprocess
import time

import pytest

from common.bench.fabric import Fabric, FabricUnavailable
from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import read_trace, step_lines
from common.model.neighbours import neighbour_sets, radii_of

from .conftest import FAST_TRAINING, RUN_TIMEOUT_S, count_steps, mts, set_args

pytestmark = pytest.mark.integration

TEAM, STEPS = 24, 12
SCENE = ("grid=[64,64]", f"searchers.count={TEAM}", f"max_steps={STEPS}", "alpha=0.001",
         "network.join_timeout_ms=60000")  # 27 processes starting at once on a loaded machine
PORT = 7447  # every host is its own network namespace: the same port on each


@pytest.fixture
def fabric():
    required = os.environ.get("MTS_REQUIRE_NETNS") == "1"
    try:
        with Fabric(["a", "b", "c"]) as made:
            yield made
    except FabricUnavailable as exc:
        if required:
            pytest.fail(f"MTS_REQUIRE_NETNS=1 but {exc}")
        pytest.skip(str(exc))


def hosts_file(path, fabric: Fabric, placement: dict[str, list[int]]) -> str:
    """A hosts file for ``placement`` (host name -> searcher ids); the server and the target on host a."""
    text = ""
    for host in fabric.hosts:
        text += (f'[[host]]\nname = "{host.name}"\nexec = {json.dumps(list(host.exec))}\n'
                 f'listen = "tcp/{host.address}:{PORT}"\nserver = {str(host.name == "a").lower()}\n'
                 f"searchers = {placement.get(host.name, [])}\n")
    path.write_text(text)
    return str(path)


def run_on_hosts(fabric: Fabric, tmp_path, name: str, placement: dict[str, list[int]], *extra: str):
    """``mts run --hosts``; the trace's step lines and each host's link counters at the first and last step."""
    out = tmp_path / name
    argv = mts("run", "--quiet", "--no-record", "--out", str(out), "--seed", "4", "--hosts",
               hosts_file(tmp_path / f"{name}.toml", fabric, placement), *extra, *set_args(*SCENE))
    run = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    marks, give_up = {}, time.monotonic() + RUN_TIMEOUT_S
    while run.poll() is None and len(marks) < 2 and time.monotonic() < give_up:
        steps = count_steps(out / "trace.jsonl")
        for mark in (1, STEPS):
            if steps >= mark and mark not in marks:
                marks[mark] = fabric.counters()
        time.sleep(0.02)
    stdout, stderr = run.communicate(timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, stderr
    return out, marks


def per_step(marks: dict, host: str, what: str = "bytes") -> float:
    return (marks[STEPS][host][what] - marks[1][host][what]) / (STEPS - 1)


def cross_pairs(trace, placement: dict[str, list[int]], config: dict) -> int:
    """Coverage messages of steps 1 .. STEPS-1 whose sender and receiver are on different hosts (from the trace's
    positions, with the neighbour sets the server computes: every position known as of the step)."""
    radius, _ = radii_of(config)
    host_of = {i: h for h, ids in placement.items() for i in ids}
    _, steps, _ = read_trace(trace)
    total = 0
    for record in steps[1:STEPS - 1]:
        known = {s["id"]: (record["t"], tuple(s["pos"])) for s in record["searchers"]}
        sets = neighbour_sets(known, horizon=record["t"] + 1, radius=radius,
                              mobility=config["searcher_mobility"])
        total += sum(host_of[i] != host_of[j] for i, peers in sets.items() for j in peers)
    return total


def test_24_searchers_on_three_hosts_match_sim_and_keep_coverage_local(fabric, tmp_path):
    config = configfile.load(None, overrides=[*FAST_TRAINING, *SCENE], seed=4)
    sim = tmp_path / "sim"
    sim.mkdir()
    run_sim(config, sim)
    expected = step_lines(sim / "trace.jsonl")
    assert len(expected) == STEPS
    # the searchers start along one edge, in id order: the first half's neighbours are the first half's
    by_position = {"b": list(range(TEAM // 2)), "c": list(range(TEAM // 2, TEAM))}
    alternate = {"b": list(range(0, TEAM, 2)), "c": list(range(1, TEAM, 2))}
    results = {}
    for name, placement in (("local", by_position), ("alternate", alternate)):
        out, marks = run_on_hosts(fabric, tmp_path, name, placement)
        assert step_lines(out / "trace.jsonl") == expected, name
        summary = json.loads((out / "summary.json").read_text())
        assert [p["role"] for p in summary["processes"]].count("router") == 2
        a, b, c = (per_step(marks, h) for h in "abc")
        results[name] = {"a": a, "b": b, "c": c, "b_c": (b + c - a) / 2,
                         "cross": cross_pairs(sim / "trace.jsonl", placement, config) / (STEPS - 2)}
    print(json.dumps(results, indent=1))  # bytes a step on each host's link; cross: coverage messages a step
    local, spread = results["local"], results["alternate"]
    assert local["cross"] < spread["cross"] / 5
    # coverage between two searchers of one host stays there: B and C exchange only the few boundary messages
    assert local["b_c"] < spread["b_c"] / 3
    # what crosses host A's link (beliefs, reports, sense) does not depend on the placement
    assert 0.8 < local["a"] / spread["a"] < 1.25

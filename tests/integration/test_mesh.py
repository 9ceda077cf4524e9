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

import itertools
import json
import subprocess
import time

import pytest
from model_variants import back_from_its_own_state, sim_with_dead_searchers

from common.bench.fabric import Fabric
from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import read_trace, step_lines
from common.model.neighbours import neighbour_sets, radii_of

from .conftest import FAST_TRAINING, RUN_TIMEOUT_S, count_steps, fabric_for, mts, set_args

pytestmark = pytest.mark.integration

TEAM, STEPS = 24, 12
SCENE = ("grid=[64,64]", f"searchers.count={TEAM}", f"max_steps={STEPS}", "alpha=0.001",
         "network.join_timeout_ms=60000")  # 27 processes starting at once on a loaded machine


@pytest.fixture
def fabric():
    yield from fabric_for(["a", "b", "c"])


def run_on_hosts(fabric: Fabric, tmp_path, name: str, placement: dict[str, list[int]], *extra: str):
    """``mts run --hosts``; the trace's step lines and each host's link counters at the first and last step."""
    out = tmp_path / name
    argv = mts("run", "--quiet", "--no-record", "--out", str(out), "--seed", "4", "--hosts",
               fabric.hosts_file(tmp_path / f"{name}.toml", placement), *extra, *set_args(*SCENE))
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
    assert set(marks) == {1, STEPS}, f"the links' counters were read at steps {sorted(marks)} only"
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
    # the placements are what the test means (from the model's trace): few neighbour pairs cross B-C by position,
    # many alternately; the runs below must show that in the bytes on the links
    cross = {name: cross_pairs(sim / "trace.jsonl", p, config) / (STEPS - 2)
             for name, p in (("local", by_position), ("alternate", alternate))}
    assert cross["local"] < cross["alternate"] / 5, cross
    results = {}
    for name, placement in (("local", by_position), ("alternate", alternate)):
        out, marks = run_on_hosts(fabric, tmp_path, name, placement)
        assert step_lines(out / "trace.jsonl") == expected, name
        summary = json.loads((out / "summary.json").read_text())
        assert [p["role"] for p in summary["processes"]].count("router") == 2
        a, b, c = (per_step(marks, h) for h in "abc")
        results[name] = {"a": a, "b": b, "c": c, "b_c": (b + c - a) / 2, "cross": cross[name]}
    print(json.dumps(results, indent=1))  # bytes a step on each host's link; cross: coverage messages a step
    local, spread = results["local"], results["alternate"]
    # coverage between two searchers of one host stays there: B and C exchange only the few boundary messages
    assert local["b_c"] < spread["b_c"] / 3, results
    # (what crosses host A's link, the beliefs, reports and sense messages, is the same work in both placements,
    # but recovery's asks and copies on a loaded machine move it by some 30 %: not asserted)


# ------------------------------------------------------------------ a host's faults
# weak sensors and greedy searchers: no detection, many short steps, so the host is back long before the end
FAULT_SCENE = ("grid=[8,8]", "searchers.count=4", "searchers.pd=0.55", "searchers.pf=0.45", "alpha=0.01",
               "max_steps=300", 'searcher_policy="greedy"')
FAULT_PLACEMENT = {"a": [0], "b": [1, 2], "c": [3]}  # host b's searchers are lost with it
# every belief 20 ms late: a step takes at least that, so the 300 steps outlast a host's return (about 4 s) on a
# quiet machine too (unpaced, a step there can take 5 ms, and the run ended before the host was back)
PACE = "[messages.belief]\ndelay_ms = 20\n"


def fault_run(fabric: Fabric, tmp_path, *, faults: str = "", at_step: int | None = None, action=None,
              placement: dict[str, list[int]] = FAULT_PLACEMENT):
    """``mts run --hosts`` of FAULT_SCENE with the faults file ``faults``; ``action()`` once step ``at_step`` is in
    the trace. The run's summary and its trace's step records."""
    out, extra = tmp_path / "run", []
    if faults:
        (tmp_path / "faults.toml").write_text(faults)
        extra = ["--faults", str(tmp_path / "faults.toml")]
    argv = mts("run", "--quiet", "--no-record", "--out", str(out), "--seed", "2", "--hosts",
               fabric.hosts_file(tmp_path / "hosts.toml", placement), *extra, *set_args(*FAULT_SCENE))
    run = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    give_up = time.monotonic() + RUN_TIMEOUT_S
    while action is not None and run.poll() is None and time.monotonic() < give_up:
        if count_steps(out / "trace.jsonl") >= at_step:
            action()
            break
        time.sleep(0.01)
    _, stderr = run.communicate(timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, stderr
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 300
    return json.loads((out / "summary.json").read_text()), steps, step_lines(out / "trace.jsonl")


def assert_back_from_their_own_state(steps, lines, ids: list[int]) -> dict[int, tuple[int, int]]:
    """Searchers ``ids`` were away for a while and came back from the state they had: the trace is the model's for
    that (tests/model_variants.py), each with its own step lost and back, and not the model's had they stayed out
    or come back from a fresh state. Their ``(gone, back)`` steps."""
    config = configfile.load(None, overrides=[*FAST_TRAINING, *FAULT_SCENE], seed=2)
    spans = {}
    for sid in ids:
        missing = [next(s for s in step["searchers"] if s["id"] == sid)["obs"] is None for step in steps]
        gone = missing.index(True)
        back = next((k for k in range(gone, len(steps)) if not missing[k]), None)
        assert back is not None, f"searcher {sid} was not back before the run ended"
        assert not any(missing[back:])
        spans[sid] = (gone, back)
    choices = [[(sid, dict(gone=spans[sid][0], **v)) for v in back_from_its_own_state(*spans[sid])] for sid in ids]
    assert any(lines == sim_with_dead_searchers(config, dict(combo)) for combo in itertools.product(*choices))
    for fresh in (False, True):  # the control: had they stayed out, or come back from a fresh state
        for p in (True, False):
            assert lines != sim_with_dead_searchers(
                config, {sid: dict(gone=spans[sid][0], peer_at_gone=p, back=spans[sid][1] if fresh else None)
                         for sid in ids})
    return spans


def test_a_hosts_router_killed_and_restarted_loses_its_searchers_then_has_them_back(fabric, tmp_path):
    """[[process]] role = "router": host b's router is SIGKILLed at step 5 and started again 0.5 s later. Its
    searcher loses the server (and the server it), keeps its state, links to the new router and is a member
    again; every process but the killed router exits 0."""
    summary, steps, lines = fault_run(fabric, tmp_path, faults=PACE + '[[process]]\nrole = "router"\nhost = "b"\n'
                                                                     'kill_at_step = 5\nrestart_after_s = 0.5\n')
    assert summary["process_faults"] == ["step 5: SIGKILL router b", "0.5 s later: restarted router b"]
    routers = [p["exit_code"] for p in summary["processes"] if p["role"] == "router"]
    assert routers == [-9, 0, 0]  # router b's killed incarnation, its successor, router c
    assert all(p["exit_code"] == 0 for p in summary["processes"] if p["role"] != "router")
    spans = assert_back_from_their_own_state(steps, lines, [1, 2])
    assert all(gone >= 5 for gone, _ in spans.values())
    print(f"away (gone, back): {spans}")


def test_a_host_cut_off_for_2_s_has_its_searchers_back(fabric, tmp_path):
    """Host b's link down for 2 s from step 5 (past the 1 s lease: its router's links to a and c close), then up:
    its router links again and its searcher is back from its own state."""
    host_b = fabric.hosts[1]

    def cut() -> None:
        fabric.cut(host_b, off=True)
        time.sleep(2.0)
        fabric.cut(host_b, off=False)

    summary, steps, lines = fault_run(fabric, tmp_path, faults=PACE, at_step=5, action=cut)
    assert all(p["exit_code"] == 0 for p in summary["processes"])
    spans = assert_back_from_their_own_state(steps, lines, [1, 2])
    print(f"away (gone, back): {spans}")


def test_latency_between_hosts_changes_nothing(fabric, tmp_path):
    """Every message delayed 5 ms (+ up to 5 ms of jitter) where it is sent: with the server and the target on host
    a and every searcher elsewhere, each belief, report and sense message crosses hosts late. (The kernel here has
    no netem qdisc, so the delay is the faults layer's, not the links'.) The trace is the sim's."""
    delays = "".join(f"[messages.{c}]\ndelay_ms = 5\njitter_ms = 5\n" for c in ("belief", "coverage", "report", "sense"))
    summary, steps, lines = fault_run(fabric, tmp_path, faults=delays, placement={"b": [0, 1], "c": [2, 3]})
    sim = tmp_path / "sim"
    sim.mkdir()
    run_sim(configfile.load(None, overrides=[*FAST_TRAINING, *FAULT_SCENE], seed=2), sim)
    assert lines == step_lines(sim / "trace.jsonl")


def test_secure_mode_through_the_mesh_matches_sim(fabric, tmp_path):
    """``mts run --hosts --secure``: every router holds its own certificate (for the hosts' addresses) and the
    rules; every role is a client of its host's router over TLS; the trace is the sim's."""
    creds = tmp_path / "creds"
    made = subprocess.run(mts("security", "init", str(creds), "--searchers", "4", "--router", "b", "--router", "c",
                              *(item for h in fabric.hosts for item in ("--host", h.address))),
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    out = tmp_path / "run"
    scene = (*FAULT_SCENE[:-2], "max_steps=40", FAULT_SCENE[-1])
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--seed", "2", "--secure", str(creds),
                             "--hosts", fabric.hosts_file(tmp_path / "hosts.toml", FAULT_PLACEMENT),
                             *set_args(*scene)), capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    assert "tls/" in (out / "logs" / "router-c.log").read_text()
    sim = tmp_path / "sim"
    sim.mkdir()
    run_sim(configfile.load(None, overrides=[*FAST_TRAINING, *scene], seed=2), sim)
    assert step_lines(out / "trace.jsonl") == step_lines(sim / "trace.jsonl")

"""Roles as separate processes: run by hand, a searcher killed mid-run, signals, invalid messages."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from model_variants import back_from_its_own_state, sim_with_a_dead_searcher

from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import read_trace, step_lines
from common.runtime.checkpoint import config_hash, write_checkpoint
from common.runtime.launcher import STOP_GRACE_S

from .conftest import (
    FAST_TRAINING,
    RUN_TIMEOUT_S,
    child_pids,
    count_steps,
    free_port,
    mts,
    pids_with,
    role,
    set_args,
    wait_for,
)

pytestmark = pytest.mark.integration

# A run that cannot detect within its steps (weak sensors, tiny alpha) and steps fast (greedy).
LONG = ("grid=[6,6]", "searchers.count=3", "searcher_policy=\"greedy\"", "target_policy=\"random\"",
        "searchers.pd=0.55", "searchers.pf=0.45", "alpha=0.01")


def _sim_lines(assignments, out: Path, seed: int) -> list[str]:
    out.mkdir()
    run_sim(configfile.load(None, overrides=[*FAST_TRAINING, *assignments], seed=seed), out)
    return step_lines(out / "trace.jsonl")


def _run_with_faults(tmp_path: Path, faults: str, *, seed: int, assignments) -> tuple[Path, subprocess.CompletedProcess]:
    """``mts run --quiet --no-record`` with ``faults`` (the faults file's text): its folder and the process."""
    path = tmp_path / "faults.toml"
    path.write_text(faults)
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--faults", str(path),
                             "--seed", str(seed), *set_args(*assignments)), capture_output=True, text=True,
                         timeout=RUN_TIMEOUT_S)
    return out, run


def _stats(path: Path) -> dict:
    return json.loads(path.read_text())


def test_roles_started_by_hand_match_sim(procs, tmp_path):
    """mts-server, mts-target and mts-searcher (no --id: the server hands them out) on an explicit endpoint."""
    assignments = ("grid=[6,6]", "searchers.count=3", "max_steps=20")
    ep, out = f"tcp/127.0.0.1:{free_port()}", tmp_path / "run"
    bin_dir = Path(sys.executable).parent
    server = procs.start([str(bin_dir / "mts-server"), "--out", str(out), "--listen", ep, "--run-id", "byhand",
                          "--seed", "5", *set_args(*assignments)], name="server")
    target = procs.start([str(bin_dir / "mts-target"), "--connect", ep, "--run-id", "byhand"], name="target")
    searchers = [procs.start(role("searcher", "--connect", ep, "--run-id", "byhand"), name=f"searcher{k}")
                 for k in range(3)]
    for p in [server, target, *searchers]:
        assert p.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log("server")
    assert step_lines(out / "trace.jsonl") == _sim_lines(assignments, tmp_path / "sim", 5)


def test_killed_searcher_is_missing_and_the_run_goes_on(procs, tmp_path):
    ep, out, rid = f"tcp/127.0.0.1:{free_port()}", tmp_path / "run", "kill"
    server = procs.start(role("server", "--out", str(out), "--listen", ep, "--run-id", rid,
                              *set_args(*LONG, "max_steps=600")), name="server")
    target = procs.start(role("target", "--connect", ep, "--run-id", rid), name="target")
    searchers = {k: procs.start(role("searcher", "--connect", ep, "--run-id", rid, "--id", str(k),
                                     "--stats", str(tmp_path / f"s{k}.json")), name=f"searcher{k}")
                 for k in range(3)}
    trace = out / "trace.jsonl"
    wait_for(lambda: count_steps(trace) >= 3, what="three steps", procs=[server])
    searchers[1].send_signal(signal.SIGKILL)
    assert searchers[1].wait(timeout=60) == -signal.SIGKILL
    assert server.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log("server")
    for p in (target, searchers[0], searchers[2]):
        assert p.wait(timeout=60) == 0

    _, steps, end = read_trace(trace)
    assert end is not None and end["steps"] == len(steps)
    obs_1 = [next(s for s in step["searchers"] if s["id"] == 1) for step in steps]
    first_missing = next(k for k, s in enumerate(obs_1) if s["obs"] is None)
    assert first_missing >= 3  # it reported before it was killed ...
    assert len(steps) > first_missing + 5  # ... and the run went on without it
    last_pos = obs_1[first_missing - 1]["pos"]
    for entry in obs_1[first_missing:]:
        assert entry["obs"] is None and entry["pos"] == last_pos
    for step in steps:
        for entry in step["searchers"]:
            if entry["id"] != 1:
                assert entry["obs"] is not None
        assert sorted(s["id"] for s in step["searchers"]) == [0, 1, 2]
    assert "searcher 1 lost" in procs.log("server")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_stops_every_role(sig, procs, tmp_path):
    out = tmp_path / "run"
    port = free_port()
    launcher = procs.start(mts("run", "--quiet", "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}",
                               *set_args(*LONG, "max_steps=1000000")), name="launcher")
    wait_for(lambda: count_steps(out / "trace.jsonl") >= 2, what="two steps", procs=[launcher])
    header, _, _ = read_trace(out / "trace.jsonl")
    run_id = header["run_id"]
    roles = pids_with(run_id)
    assert sorted(roles) == sorted(child_pids(launcher.pid)) and len(roles) == 5
    assert all(f"tcp/127.0.0.1:{port}" in " ".join(Path(f"/proc/{pid}/cmdline").read_text().split("\0"))
               for pid in roles)
    os.kill(launcher.pid, sig)
    assert launcher.wait(timeout=120) == 128 + sig
    assert pids_with(run_id) == []
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert sorted(p["pid"] for p in summary["processes"]) == sorted(roles)
    assert all(p["exit_code"] is not None for p in summary["processes"])
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is None and summary["steps"] == len(steps) >= 2


def test_invalid_messages_are_rejected_and_change_nothing(procs, tmp_path):
    assignments = ("grid=[6,6]", "searchers.count=3", "max_steps=25", "negotiation_rounds=1")
    ep, out, rid = f"tcp/127.0.0.1:{free_port()}", tmp_path / "run", "intruded"
    stats = {name: tmp_path / f"{name}.json" for name in ("server", "target", "s0", "s1", "s2")}
    server = procs.start(role("server", "--out", str(out), "--listen", ep, "--run-id", rid, "--seed", "2",
                              "--stats", str(stats["server"]), *set_args(*assignments)), name="server")
    ready = tmp_path / "intruder.out"
    with open(ready, "wb") as handle:
        intruder = procs.start([sys.executable, str(Path(__file__).with_name("intruder.py")), ep, rid, "6", "6"],
                               name="intruder", stdout=handle)
    wait_for(lambda: "ready" in ready.read_text(), what="the intruder", procs=[server, intruder])
    others = [procs.start(role("target", "--connect", ep, "--run-id", rid, "--stats", str(stats["target"])),
                          name="target")]
    others += [procs.start(role("searcher", "--connect", ep, "--run-id", rid, "--id", str(k),
                                "--stats", str(stats[f"s{k}"])), name=f"searcher{k}") for k in range(3)]
    for p in [server, *others]:
        assert p.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log("server")
    assert intruder.wait(timeout=60) == 0, procs.log("intruder")

    assert step_lines(out / "trace.jsonl") == _sim_lines(assignments, tmp_path / "sim", 2)
    counts = {name: _stats(path)["messages"] for name, path in stats.items()}
    for name in stats:
        assert counts[name]["rejected"] > 0, (name, counts[name])
    server_log, target_log = procs.log("server"), procs.log("target")
    for reason in ("not a msgpack payload", "unsupported protocol version", "expected an integer",
                   "differs from id 0 in the key", "is not a non-negative integer", "not one of searcher, target",
                   "liveliness token of unknown searcher 99"):
        assert reason in server_log, reason
    assert "cells are not the coverage square" in target_log
    assert "prior of shape" in target_log
    searcher_logs = "".join(procs.log(f"searcher{k}") for k in range(3))
    for reason in ("a probability outside [0, 1]", "above negotiation_rounds", "differs from id 0 in the key",
                   "is not for searcher 0 from another searcher"):
        assert reason in searcher_logs, reason
    summary = json.loads((out / "summary.json").read_text())
    assert summary["messages"]["rejected"] == counts["server"]["rejected"]


def test_mts_run_reports_a_bad_config_in_one_line(tmp_path):
    run = subprocess.run(mts("run", "--out", str(tmp_path / "r"), "--searchers", "0"), capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "mts run: invalid config: searchers.count = 0: must be an integer >= 1"
    ]


def test_message_faults_are_survived_and_counted(tmp_path):
    faults = tmp_path / "faults.toml"
    faults.write_text(
        "[messages.report]\ndrop = 0.2\nduplicate = 0.3\ndelay_ms = 1\njitter_ms = 2\n"
        "[messages.coverage]\nduplicate = 0.3\nreorder = 0.3\n"
        "[messages.belief]\nduplicate = 0.3\n"
        "[messages.sense]\ndelay_ms = 1\n"
    )
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--out", str(out), "--faults", str(faults),
                             *set_args(*LONG, "max_steps=40", "network.deadline_ms=400", "network.recover=false")),
                         capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == end["steps"] == 40
    lost = sum(entry["obs"] is None for step in steps for entry in step["searchers"])
    summary = json.loads((out / "summary.json").read_text())
    m = summary["messages"]
    assert lost > 0 and m["dropped"] > 0  # dropped reports, and duplicates dropped by their receivers
    assert m["rejected"] == 0  # faults are not invalid messages


def test_scheduled_kill_of_a_searcher(tmp_path):
    """The run goes on without the killed searcher exactly as the in-process model says it should."""
    assignments = ("grid=[6,6]", "searchers.count=3", "alpha=0.01", "max_steps=80")
    faults = tmp_path / "faults.toml"
    faults.write_text('[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 3\n')
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--faults", str(faults),
                             "--seed", "2", *set_args(*assignments)), capture_output=True, text=True,
                         timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr  # the run survived the fault it was given
    assert "exited with code" not in run.stderr
    summary = json.loads((out / "summary.json").read_text())
    searchers = [p for p in summary["processes"] if p["role"] == "searcher"]
    assert [p["exit_code"] for p in searchers] == [0, -9, 0] and searchers[1]["killed_for_good"] is True
    assert summary["process_faults"][0].endswith("SIGKILL searcher 1")
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 80
    obs_1 = [next(s["obs"] for s in step["searchers"] if s["id"] == 1) for step in steps]
    assert all(o is not None for o in obs_1[:4]) and obs_1[-1] is None
    gone = obs_1.index(None)
    config = configfile.load(None, overrides=[*FAST_TRAINING, *assignments], seed=2)
    lines = step_lines(out / "trace.jsonl")
    assert any(lines == sim_with_a_dead_searcher(config, 1, gone, peer_at_gone=p, moved_at_gone=moved)
               for p in (True, False) for moved in (False, True))
    assert lines != _sim_lines(assignments, tmp_path / "sim", 2)  # the control: the kill did change the run


def test_a_killed_searcher_restarts_from_its_checkpoint(tmp_path):
    """[[process]] kill_at_step + restart_after_s: the searcher is killed, started again with --resume,
    joins again and reports to the end; its sensor stream goes on from its checkpoint, not from the seed."""
    faults = tmp_path / "faults.toml"
    faults.write_text('[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 3\nrestart_after_s = 0.2\n')
    out = tmp_path / "run"
    assignments = (*LONG, 'searcher_policy="lookahead"', "max_steps=1500")  # weak sensors: no detection
    run = subprocess.run(mts("run", "--no-record", "--out", str(out), "--faults", str(faults), "--seed", "7",
                             *set_args(*assignments)), capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr  # the restarted searcher ended well: no role failed
    assert "; 5 processes (1 restart); " in run.stdout
    summary = json.loads((out / "summary.json").read_text())
    ones = [p for p in summary["processes"] if p["role"] == "searcher" and p["id"] == 1]
    assert [p["exit_code"] for p in ones] == [-9, 0] and ones[0]["replaced_by"] == ones[1]["pid"]
    assert summary["process_faults"] == ["step 3: SIGKILL searcher 1",
                                         "0.2 s later: restarted searcher 1 from its checkpoint"]
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 1500
    entries = [next(s for s in step["searchers"] if s["id"] == 1) for step in steps]
    gone = next(k for k, e in enumerate(entries) if e["obs"] is None)
    back = next((k for k in range(gone, len(steps)) if entries[k]["obs"] is not None), None)
    assert gone >= 3 and back is not None, "searcher 1 was not back before the run ended"
    assert all(e["obs"] is None and e["pos"] == entries[gone - 1]["pos"] for e in entries[gone:back])
    assert all(e["obs"] is not None for e in entries[back:])  # a member again, to the end
    # back one move from its checkpoint's position, which is at most one move from that of gone - 1: its checkpoint
    # is of gone - 1, of gone - 2 (killed before writing it) or of gone (killed after it, before its report of gone
    # went out); the variants below say which
    assert max(abs(a - b) for a, b in zip(entries[back]["pos"], entries[gone - 1]["pos"])) <= 2
    assert "searcher 1 joined again" in (out / "logs" / "server.log").read_text()
    # The whole run is the in-process model's with searcher 1 away from gone to back, then restarted from its
    # checkpoint: that of the end of step gone - 1, or of gone - 2 if it was killed between sending its report
    # and writing its checkpoint, or of gone if it was killed after its checkpoint but before zenoh's thread
    # wrote its report of gone out; b(gone) counted it as a peer or not (did the server see it go first?).
    config = configfile.load(None, overrides=[*FAST_TRAINING, *assignments], seed=7)
    lines = step_lines(out / "trace.jsonl")
    variants = [dict(peer_at_gone=p, back=back, checkpoint_at=c) for p in (True, False) for c in (gone - 1, gone - 2)]
    variants += [dict(peer_at_gone=p, back=back, checkpoint_at=gone, moved_at_gone=True) for p in (True, False)]
    assert any(lines == sim_with_a_dead_searcher(config, 1, gone, **v) for v in variants)
    # the control: restarted from the seed instead of its checkpoint, the run would differ
    assert not any(lines == sim_with_a_dead_searcher(config, 1, gone, peer_at_gone=p, back=back)
                   for p in (True, False))
    header = json.loads((out / "trace.jsonl").read_text().splitlines()[0])
    checkpoint = json.loads((out / "checkpoints" / "searcher-1.json").read_text())
    assert checkpoint["t"] == len(steps) - 1 and checkpoint["run_id"] == header["run_id"]


def test_a_searcher_frozen_past_the_lease_comes_back_with_its_own_state(tmp_path):
    """[[process]] pause_at_step + pause_steps: searcher 1 is frozen (SIGSTOP) while the server waits for its
    report, so longer than the 1 s liveliness lease: the server counts it lost and goes on. Woken (SIGCONT), it
    waits for the server's token to come back, the server sees its token come back and counts it again from its
    next broadcast, and it goes on from the state it had. Every process exits 0, and the run is the in-process
    model's with searcher 1 away for those steps."""
    faults = tmp_path / "faults.toml"
    faults.write_text('[[process]]\nrole = "searcher"\nid = 1\npause_at_step = 5\npause_steps = 3\n')
    out = tmp_path / "run"
    assignments = ("grid=[6,6]", "searchers.count=3", "searchers.pd=0.55", "searchers.pf=0.45", "alpha=0.01",
                   "max_steps=300", 'searcher_policy="greedy"')  # weak sensors: no detection
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--faults", str(faults),
                             "--seed", "2", *set_args(*assignments)), capture_output=True, text=True,
                         timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [p["exit_code"] for p in summary["processes"]] == [0] * 5
    stop, cont = summary["process_faults"]
    assert re.fullmatch(r"step \d+: SIGSTOP searcher 1", stop) and re.fullmatch(r"step \d+: SIGCONT searcher 1", cont)
    server_log = (out / "logs" / "server.log").read_text()
    assert "searcher 1 lost (liveliness token gone)" in server_log
    assert "searcher 1 is back after it was lost" in server_log
    assert "the server is back after" in (out / "logs" / "searcher-1.log").read_text()
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 300
    missing = [next(s for s in step["searchers"] if s["id"] == 1)["obs"] is None for step in steps]
    gone = missing.index(True)
    back = next((k for k in range(gone, len(steps)) if not missing[k]), None)
    assert gone >= 5 and back is not None, "searcher 1 was not back before the run ended"
    assert not any(missing[back:])  # a member again, to the end
    config = configfile.load(None, overrides=[*FAST_TRAINING, *assignments], seed=2)
    lines = step_lines(out / "trace.jsonl")
    assert any(lines == sim_with_a_dead_searcher(config, 1, gone, **v) for v in back_from_its_own_state(gone, back))
    # the control: had it stayed out (as before), or come back from a fresh state, the run would differ
    assert not any(lines == sim_with_a_dead_searcher(config, 1, gone, peer_at_gone=p, back=b)
                   for p in (True, False) for b in (None, back))


def test_a_server_killed_for_good_fails_the_run_and_every_member_is_stopped(tmp_path):
    """The members wait for a server they lost (a frozen member loses it too), but one killed for good never
    comes back: mts run says so, stops them, and exits 1 with every process reaped."""
    out, run = _run_with_faults(tmp_path, '[[process]]\nrole = "server"\nkill_at_step = 5\n', seed=2,
                                assignments=("grid=[6,6]", "searchers.count=3", "max_steps=300",
                                             'searcher_policy="greedy"'))
    assert run.returncode == 1
    assert "mts run: server exited with code -9" in run.stderr
    for member in ("target", "searcher 0", "searcher 1", "searcher 2"):  # stopped (SIGTERM) while they waited
        assert f"mts run: {member} exited with code 143" in run.stderr
    assert "lost the server; waiting up to" in run.stderr
    assert "the run failed after" in run.stdout


def test_a_server_killed_while_it_stops_the_run_finds_it_over_when_it_comes_back(tmp_path):
    """Killed at the last step's status line (in practice while it tells the members to stop, after the trace's
    end record), restarted: the run exits 0 with the sim's trace. Then, by hand and deterministically, a server
    resumed on that finished run keeps the trace, says the run is over and exits 0 at once."""
    assignments = ("grid=[6,6]", "searchers.count=2", "max_steps=8", "alpha=0.01")
    out, run = _run_with_faults(tmp_path, '[[process]]\nrole = "server"\nkill_at_step = 7\nrestart_after_s = 0.2\n',
                                seed=5, assignments=assignments)
    assert run.returncode == 0, run.stderr
    assert step_lines(out / "trace.jsonl") == _sim_lines(assignments, tmp_path / "sim", 5)
    server_log = (out / "logs" / "server.log").read_text()
    assert "the run was already over" in server_log or "resumed from the checkpoint of step 6" in server_log
    header, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 8
    trace_bytes = (out / "trace.jsonl").read_bytes()
    again = subprocess.run(
        [sys.executable, "-m", "server", "--run-id", header["run_id"], "--out", str(out),
         "--listen", f"tcp/127.0.0.1:{free_port()}", "--checkpoint", str(out / "checkpoints" / "server.json"),
         "--resume", "--seed", "5", *set_args(*assignments)], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "the run was already over when this server was killed (its trace ends at step 7)" in again.stderr
    assert (out / "trace.jsonl").read_bytes() == trace_bytes  # not cut back to the checkpoint
    assert json.loads((out / "summary.json").read_text())["steps"] == 8


@pytest.mark.parametrize("victim", ["target", "searcher"])
def test_a_slow_role_slows_the_run_and_changes_nothing_else(victim, tmp_path):
    """[[process]] stall_ms: the role is stopped for that long after every step's status line from
    stall_from_step on. Its peers wait for it (within the deadline): the step lines are the clean run's."""
    who = 'role = "searcher"\nid = 0\n' if victim == "searcher" else 'role = "target"\n'
    assignments = ("grid=[6,6]", "searchers.count=2", "alpha=0.01", "max_steps=12")
    out, run = _run_with_faults(tmp_path, f"[[process]]\n{who}stall_ms = 150\nstall_from_step = 2\n", seed=4,
                                assignments=assignments)
    assert run.returncode == 0, run.stderr
    assert step_lines(out / "trace.jsonl") == _sim_lines(assignments, tmp_path / "sim", 4)
    summary = json.loads((out / "summary.json").read_text())
    label = "searcher 0" if victim == "searcher" else "target"
    assert summary["process_faults"][0].endswith(f"{label} stalls 150 ms every step from here")
    # steps 3 .. 11 wait out stalls of the role they need: not every one (a stall that begins after the role
    # did its part of the next step too is waited out by nobody), but the clean run takes some 0.1 s in all
    assert summary["wall_s"] >= 0.150 * 4


@pytest.mark.parametrize(("kill_at", "restart_after_s"), [(3, 0.0), (2, 60.0)])
def test_a_run_that_ends_before_a_restarted_searcher_is_back_survived_its_fault(kill_at, restart_after_s, tmp_path):
    """The run's end overtakes a planned restart: the searcher, started again, is still starting when the server
    ends (the launcher stops it), or its restart is not due yet. Nothing failed: mts run exits 0."""
    # the last step after the kill waits 0.3 s for the missing report: less than a new process needs to start
    assignments = ("grid=[6,6]", "alpha=0.01", "max_steps=5", "network.deadline_ms=300")
    began = time.monotonic()
    out, run = _run_with_faults(
        tmp_path, f'[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = {kill_at}\nrestart_after_s = {restart_after_s}\n',
        seed=3, assignments=assignments)
    assert run.returncode == 0, run.stderr
    assert "exited with code" not in run.stderr
    summary = json.loads((out / "summary.json").read_text())
    ones = [p for p in summary["processes"] if p["role"] == "searcher" and p["id"] == 1]
    assert ones[0]["exit_code"] == -9 and ones[-1].get("restart_overtaken") is True
    assert len(ones) == (2 if restart_after_s < 1 else 1)  # started again, or never (the run ended first)
    # not back in the run (not in the last status line's members), it is not given the grace a member gets
    assert time.monotonic() - began < STOP_GRACE_S
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 5
    assert next(s for s in steps[-1]["searchers"] if s["id"] == 1)["obs"] is None  # not back before the end


@pytest.mark.parametrize("victim", ["server", "target"])
def test_a_killed_server_or_target_restarts_and_the_trace_is_unchanged(victim, tmp_path):
    """[[process]] kill_at_step + restart_after_s of the server or the target: its peers wait for it
    (--wait-server-s, --wait-target-s; the searchers ask their sense queries again until the target
    answers), it resumes from its checkpoint, and the step records are byte-identical to the sim's."""
    assignments = ("grid=[6,6]", "searchers.count=3", "max_steps=40", "alpha=0.01")
    faults = tmp_path / "faults.toml"
    faults.write_text(f'[[process]]\nrole = "{victim}"\nkill_at_step = 5\nrestart_after_s = 0.3\n')
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--faults", str(faults),
                             "--seed", "4", *set_args(*assignments)), capture_output=True, text=True,
                         timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    lines = step_lines(out / "trace.jsonl")
    assert len(lines) == 40 and lines == _sim_lines(assignments, tmp_path / "sim", 4)
    summary = json.loads((out / "summary.json").read_text())
    killed = [p for p in summary["processes"] if p["role"] == victim]
    assert [p["exit_code"] for p in killed] == [-9, 0] and killed[0]["replaced_by"] == killed[1]["pid"]
    assert summary["process_faults"] == [f"step 5: SIGKILL {victim}",
                                         f"0.3 s later: restarted {victim} from its checkpoint"]
    assert summary["steps"] == 40 and summary["wall_s"] > 0
    server_log = (out / "logs" / "server.log").read_text()
    if victim == "server":
        # the launcher kills it once it reads "status 5", by which time it may have done a step or two more
        resumed_at = re.search(r"resumed from the checkpoint of step (\d+)", server_log)
        assert resumed_at is not None and int(resumed_at.group(1)) >= 5, server_log
        for name in ("target", "searcher-0", "searcher-1", "searcher-2"):
            assert "the server is back after" in (out / "logs" / f"{name}.log").read_text()
    else:
        assert "the target is back" in server_log


@pytest.mark.parametrize("victim", ["server", "target"])
def test_a_role_killed_at_any_moment_resumes_by_hand(victim, procs, tmp_path):
    """Roles by hand: the server or the target, killed whenever the test gets to it (mid-step, mid-write),
    started again with --resume, goes on from its last whole checkpoint: the trace has no partial or
    repeated line, and its steps equal the sim's."""
    assignments = ("grid=[6,6]", "searchers.count=2", "max_steps=300", "alpha=0.01", 'searcher_policy="greedy"')
    ep, out, rid = f"tcp/127.0.0.1:{free_port()}", tmp_path / "run", "restart"
    server_argv = role("server", "--out", str(out), "--listen", ep, "--run-id", rid, "--seed", "6",
                       "--wait-target-s", "60", *set_args(*assignments))
    target_argv = role("target", "--connect", ep, "--run-id", rid, "--wait-server-s", "60")
    argv = {"server": server_argv, "target": target_argv}
    argv[victim] = [*argv[victim], "--checkpoint", str(tmp_path / f"{victim}.json")]
    roles = {name: procs.start(argv[name], name=name) for name in ("server", "target")}
    for k in range(2):
        roles[f"searcher{k}"] = procs.start(role("searcher", "--connect", ep, "--run-id", rid, "--id", str(k),
                                                 "--wait-server-s", "60"), name=f"searcher{k}")
    trace = out / "trace.jsonl"
    wait_for(lambda: count_steps(trace) >= 20, what="twenty steps", procs=[roles[victim]])
    roles[victim].send_signal(signal.SIGKILL)
    assert roles[victim].wait(timeout=60) == -signal.SIGKILL
    assert count_steps(trace) < 300, "the run ended before the kill: nothing was resumed"
    if victim == "server":  # a resume with another config is refused (here: another seed)
        other = [("7" if a == "6" and argv[victim][k - 1] == "--seed" else a) for k, a in enumerate(argv[victim])]
        wrong = subprocess.run([*other, "--resume"], capture_output=True, text=True, timeout=120)
        assert wrong.returncode == 2 and "the checkpoint of a run with another config" in wrong.stderr
    roles[victim] = procs.start([*argv[victim], "--resume"], name=f"{victim}2")
    for name, p in roles.items():
        assert p.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log(name if p is not roles[victim] else f"{victim}2")
    assert step_lines(trace) == _sim_lines(assignments, tmp_path / "sim", 6)
    _, steps, end = read_trace(trace)  # one header, every step once, one end
    assert [s["t"] for s in steps] == list(range(300)) and end["steps"] == 300
    if victim == "server":
        assert "resumed from the checkpoint of step" in procs.log("server2")
    else:
        assert "the target's liveliness token is gone" in procs.log("server")


def test_a_dead_target_fails_the_run(tmp_path):
    faults = tmp_path / "faults.toml"
    faults.write_text('[[process]]\nrole = "target"\nkill_at_step = 2\n')
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--out", str(out), "--faults", str(faults), *set_args(*LONG, "max_steps=500")),
                         capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 1
    assert "the run failed after" in run.stdout and "the target process is gone" in run.stderr
    summary = json.loads((out / "summary.json").read_text())
    codes = {(p["role"], p["id"]): p["exit_code"] for p in summary["processes"]}
    assert codes[("server", None)] == 1 and codes[("target", None)] == -9
    assert all(code == 0 for (r, _), code in codes.items() if r == "searcher")  # told to stop, not crashed
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is None and 3 <= len(steps) < 500


@pytest.mark.parametrize("extra, message", [
    (["--id", "1", "--resume"], "--resume needs --checkpoint FILE"),
    (["--resume", "--checkpoint", "c.json"], "--resume needs --id"),
    (["--id", "1", "--resume", "--checkpoint", "missing.json"], "no checkpoint at missing.json"),
])
def test_a_bad_resume_is_one_line_and_exit_code_2(extra, message, tmp_path):
    (tmp_path / "c.json").write_text("{}")
    run = subprocess.run(role("searcher", "--connect", f"tcp/127.0.0.1:{free_port()}", *extra), cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"searcher {1 if '1' in extra else '?'}: ") and message in lines[0]


def test_a_broken_server_checkpoint_is_one_line_and_exit_code_2(tmp_path):
    """A checkpoint of the right run and config whose state does not fit: one line, exit 2, no traceback."""
    config = configfile.load(None, overrides=[*FAST_TRAINING, "grid=[6,6]"], seed=1)
    checkpoint = tmp_path / "server.json"
    write_checkpoint(checkpoint, {
        "role": "server", "id": None, "run_id": "broken", "t": 3, "model": {"prior": [[0.5]]}, "last": {},
        "truth_last": [3, 1, 1], "members": [0], "lost": [], "trace_bytes": 0, "wall_s": 0.5,
        "config_hash": config_hash(config),
    })
    run = subprocess.run(role("server", "--out", str(tmp_path / "run"), "--listen", f"tcp/127.0.0.1:{free_port()}",
                              "--run-id", "broken", "--seed", "1", *set_args("grid=[6,6]"),
                              "--checkpoint", str(checkpoint), "--resume"),
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("server: --resume: ") and "does not fit this run" in lines[0]

"""``mts compose``: real faults applied to the swarm's containers (docker kill / start, pause / unpause,
network disconnect / connect), each checked against the model, byte for byte.

Skipped only where no Docker engine answers (the image fixture and the rules are in conftest.py). A run that
cannot detect within its steps (weak sensors, tiny alpha) and steps fast (greedy, 6x6), so that each fault
lands mid-run.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from model_variants import back_from_its_own_state, sim_with_a_dead_searcher
from rerun.chunk import RrdReader

from common.contract import configfile
from common.contract.rundir import recording_id_for
from common.contract.trace import read_trace, step_lines

from .conftest import REPO, require_engine, sim_step_lines

pytestmark = pytest.mark.docker

ASSIGNMENTS = ("grid=[6,6]", "searchers.count=3", 'searcher_policy="greedy"', 'target_policy="random"',
               "searchers.pd=0.55", "searchers.pf=0.45", "alpha=0.01",
               "training.episodes=4", "training.steps=10", "training.belief_points=21")  # Phase 1 in seconds
RUN_TIMEOUT_S = 600


def _settings(*more: str) -> list[str]:
    return [item for a in (*ASSIGNMENTS, *more) for item in ("--set", a)]


def _compose(tmp_path: Path, image: str, faults: str, *, seed: int, more: tuple[str, ...], record: bool = False):
    """``mts compose`` with ``faults`` (the faults file's text), ``--no-record`` unless ``record``: its folder, the
    process and the summary."""
    path = tmp_path / "faults.toml"
    path.write_text(faults)
    out = tmp_path / "run"
    run = subprocess.run([sys.executable, "-m", "common.cli", "compose", "--out", str(out), "--image", image,
                          "--faults", str(path), "--seed", str(seed), *_settings(*more),
                          *([] if record else ["--no-record"])],
                         capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=REPO)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return out, run, summary


def _container(summary: dict, service: str) -> dict:
    return next(c for c in summary["containers"] if c["service"] == service)


def _no_project_left(summary: dict) -> bool:
    """The run's containers, network and volumes are gone (down -v)."""
    project = summary["compose_project"]
    names = subprocess.run(["docker", "ps", "-aq", "--filter", f"name={project}"], capture_output=True, text=True,
                           timeout=60).stdout.split()
    volumes = subprocess.run(["docker", "volume", "ls", "-q", "--filter", f"name={project}"], capture_output=True,
                             text=True, timeout=60).stdout.split()
    networks = subprocess.run(["docker", "network", "ls", "-q", "--filter", f"name={project}"], capture_output=True,
                              text=True, timeout=60).stdout.split()
    return not names and not volumes and not networks


def _searcher_away(out: Path, sid: int) -> tuple[int | None, int | None, int]:
    """(the first step whose report of ``sid`` is missing, the first after it with one again, the steps)."""
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == end["steps"]
    missing = [next(s for s in step["searchers"] if s["id"] == sid)["obs"] is None for step in steps]
    gone = missing.index(True) if any(missing) else None
    back = next((k for k in range(gone, len(steps)) if not missing[k]), None) if gone is not None else None
    return gone, back, len(steps)


@pytest.mark.parametrize("victim", ["server", "target"])
def test_a_killed_server_or_target_container_comes_back_and_the_trace_is_the_sims(victim, image, tmp_path):
    """docker kill, docker start 0.5 s later: the container resumes from its checkpoint on the volume, its
    peers waited for it (--wait-server-s, --wait-target-s), and the step lines are mts sim's. The target is
    back in seconds: the searchers' deadline (network.deadline_ms) must outlast that."""
    more = ("max_steps=300", "network.deadline_ms=30000")
    out, run, summary = _compose(
        tmp_path, image, f'[[container]]\nservice = "{victim}"\nkill_at_step = 10\nrestart_after_s = 0.5\n',
        seed=4, more=more)
    assert run.returncode == 0, run.stderr + run.stdout
    assert step_lines(out / "trace.jsonl") == sim_step_lines(tmp_path / "sim", seed=4, settings=_settings(*more))
    kill, start = summary["container_faults"]
    assert re.fullmatch(rf"step (\d+): docker kill {victim}", kill) and int(kill.split()[1][:-1]) >= 10
    assert re.fullmatch(rf"\d+\.\d s after the kill: docker start {victim} \(it resumes from its checkpoint\)", start)
    assert _container(summary, victim) == {"service": victim, "exit_code": 0, "earlier_exit_codes": [137]}
    assert all(c["exit_code"] == 0 for c in summary["containers"])
    server_log = (out / "logs" / "server.log").read_text()
    if victim == "server":
        assert re.search(r"resumed from the checkpoint of step (\d+)", server_log), server_log[-2000:]
        for member in ("target", "searcher-0", "searcher-1", "searcher-2"):
            assert "the server is back after" in (out / "logs" / f"{member}.log").read_text()
    else:
        assert "the target is back" in server_log
    assert _no_project_left(summary)


def test_a_killed_searcher_container_comes_back_and_the_trace_is_the_models(image, tmp_path):
    """docker kill of searcher 1, docker start 0.5 s later: the run goes on without it, it resumes from its
    checkpoint and joins again; the trace is the in-process model's with it away for those steps. The run is
    recorded: the killed container's part and its successor's are merged with the others' into one recording,
    which shows searcher 1 before it was killed and after it came back."""
    more = ("max_steps=1000",)
    # the container is back some 4-7 s later: each belief comes 15 ms late (latency within the deadline changes
    # no step; the server's, so none dies with the killed searcher), so the 1000 steps take 15 s at least
    out, run, summary = _compose(
        tmp_path, image, '[messages.belief]\ndelay_ms = 15\n'
        '[[container]]\nservice = "searcher-1"\nkill_at_step = 10\nrestart_after_s = 0.5\n', seed=7, more=more,
        record=True)
    assert run.returncode == 0, run.stderr + run.stdout
    assert _container(summary, "searcher-1") == {"service": "searcher-1", "exit_code": 0, "earlier_exit_codes": [137]}
    gone, back, n = _searcher_away(out, 1)
    assert gone is not None and gone >= 10 and back is not None, "searcher 1 was not back before the run ended"
    assert "searcher 1 joined again" in (out / "logs" / "server.log").read_text()
    config = configfile.load(None, overrides=[*ASSIGNMENTS, *more], seed=7)
    lines = step_lines(out / "trace.jsonl")
    # restarted from its checkpoint of the end of step gone - 1 (or gone - 2: killed between its report and
    # its checkpoint; or gone: killed after its checkpoint, before zenoh's thread wrote its report of gone out);
    # b(gone) counted it as a peer or not (did the server see it go first?)
    variants = [dict(peer_at_gone=p, back=back, checkpoint_at=c) for p in (True, False) for c in (gone - 1, gone - 2)]
    variants += [dict(peer_at_gone=p, back=back, checkpoint_at=gone, moved_at_gone=True) for p in (True, False)]
    assert any(lines == sim_with_a_dead_searcher(config, 1, gone, **v) for v in variants)
    # the control: started from the seed instead of its checkpoint, the run would differ
    assert not any(lines == sim_with_a_dead_searcher(config, 1, gone, peer_at_gone=p, back=back)
                   for p in (True, False))
    # the recording: merged (the parts gone), one recording id, searcher 1's steps up to its kill and from its return
    assert f"recording {out / 'recording.rrd'}; replay it with: mts replay {out}" in run.stdout
    assert not (out / "recording").exists() and summary["recording_id"] == recording_id_for(
        json.loads((out / "trace.jsonl").read_text().splitlines()[0])["run_id"])
    reader = RrdReader(out / "recording.rrd")
    assert [r.recording_id for r in reader.recordings()] == [summary["recording_id"]]
    rows: dict[str, set] = {}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        if "step" in batch.schema.names:
            rows.setdefault(chunk.entity_path, set()).update(batch.column("step").to_pylist())
    assert rows["/metrics/entropy"] == set(range(n))  # the server's, every step
    ones = rows["/world/searchers/1"]
    assert set(range(gone - 1)) <= ones and set(range(back, n)) <= ones and not ones & set(range(gone + 1, back))
    assert _no_project_left(summary)


def test_a_searcher_paused_for_less_than_the_lease_changes_nothing(image, tmp_path):
    """docker pause of searcher 1, docker unpause as soon as the pause has held (pause_steps = 0): a few
    tenths of a second, inside the 1 s liveliness lease. Its peers and the server wait for it: the step
    lines are mts sim's."""
    more = ("max_steps=300",)
    out, run, summary = _compose(
        tmp_path, image, '[[container]]\nservice = "searcher-1"\npause_at_step = 10\npause_steps = 0\n',
        seed=4, more=more)
    assert run.returncode == 0, run.stderr + run.stdout
    assert step_lines(out / "trace.jsonl") == sim_step_lines(tmp_path / "sim", seed=4, settings=_settings(*more))
    pause, unpause = summary["container_faults"]
    assert re.fullmatch(r"step \d+: docker pause searcher-1", pause)
    held_s = float(re.fullmatch(r"step \d+: docker unpause searcher-1 \((\d+\.\d+) s after the pause\)",
                                unpause).group(1))
    assert held_s < 1.0
    assert "lost" not in (out / "logs" / "server.log").read_text()
    assert _no_project_left(summary)


def test_a_searcher_paused_past_the_lease_comes_back_with_its_own_state(image, tmp_path):
    """docker pause of searcher 1 for 2 steps of the server (which cannot do them without its report, so the
    pause outlasts the 1 s lease): the server counts it lost; unpaused, its token comes back, the server counts
    it again, and it goes on from the state it had. The trace is the model's with it away for those steps."""
    more = ("max_steps=300",)
    out, run, summary = _compose(
        tmp_path, image, '[[container]]\nservice = "searcher-1"\npause_at_step = 10\npause_steps = 2\n',
        seed=4, more=more)
    assert run.returncode == 0, run.stderr + run.stdout
    assert all(c["exit_code"] == 0 for c in summary["containers"])
    pause, unpause = summary["container_faults"]
    assert re.fullmatch(r"step \d+: docker pause searcher-1", pause)
    assert re.fullmatch(r"step \d+: docker unpause searcher-1 \(\d+\.\d+ s after the pause\)", unpause)
    server_log = (out / "logs" / "server.log").read_text()
    assert "searcher 1 lost" in server_log and "searcher 1 is back after it was lost" in server_log
    gone, back, n = _searcher_away(out, 1)
    assert gone is not None and gone >= 10 and back is not None, "searcher 1 was not back before the run ended"
    config = configfile.load(None, overrides=[*ASSIGNMENTS, *more], seed=4)
    lines = step_lines(out / "trace.jsonl")
    assert any(lines == sim_with_a_dead_searcher(config, 1, gone, **v) for v in back_from_its_own_state(gone, back))
    assert _no_project_left(summary)


@pytest.mark.parametrize("cut_steps", [0, 2])
def test_a_searcher_cut_off_the_network(cut_steps, image, tmp_path):
    """docker network disconnect of searcher 1, docker network connect (the same address and name) once
    the server did cut_steps more steps. A short cut (0 steps: a few tenths of a second) is invisible: TCP
    carries on, and the trace is mts sim's. A long one (2 steps: the server cannot do them without its
    report, so the cut outlasts the 1 s lease) makes the searcher lost; it reconnects, waits for the server
    (--wait-server-s), the server sees its token come back and counts it again, and it goes on from the
    state it had: the trace is the model's with it away for those steps."""
    more = ("max_steps=300",) if cut_steps == 0 else ("max_steps=1000",)
    # a long cut: the run must outlast the reconnect (about 5 s), however fast the steps are: each belief comes
    # 15 ms late (latency within the deadline changes no step), so the 1000 steps take 15 s at least
    slow = "" if cut_steps == 0 else "[messages.belief]\ndelay_ms = 15\n"
    out, run, summary = _compose(
        tmp_path, image,
        f'{slow}[[container]]\nservice = "searcher-1"\ndisconnect_at_step = 10\ndisconnect_steps = {cut_steps}\n',
        seed=4, more=more)
    assert run.returncode == 0, run.stderr + run.stdout
    cut, connect = summary["container_faults"]
    assert re.fullmatch(r"step \d+: docker network disconnect searcher-1", cut)
    cut_s = float(re.fullmatch(r"step \d+: docker network connect searcher-1 \((\d+\.\d+) s after the disconnect\)",
                               connect).group(1))
    assert all(c["exit_code"] == 0 and "overtaken" not in c for c in summary["containers"])
    lines = step_lines(out / "trace.jsonl")
    server_log = (out / "logs" / "server.log").read_text()
    if cut_steps == 0:
        assert cut_s < 1.0 and "lost" not in server_log
        assert lines == sim_step_lines(tmp_path / "sim", seed=4, settings=_settings(*more))
    else:
        # the lease (1 s) ran out first: it counts from the searcher's last message, which may come before
        # `docker network disconnect` returns, where the cut is timed from (0.99 s was seen); the server's log
        # says it below
        assert cut_s >= 0.5
        gone, back, n = _searcher_away(out, 1)
        assert gone is not None and gone >= 10 and back is not None, "searcher 1 was not back before the run ended"
        assert "searcher 1 lost" in server_log and "searcher 1 is back after it was lost" in server_log
        assert "the server is back after" in (out / "logs" / "searcher-1.log").read_text()
        config = configfile.load(None, overrides=[*ASSIGNMENTS, *more], seed=4)
        assert any(lines == sim_with_a_dead_searcher(config, 1, gone, **v) for v in back_from_its_own_state(gone, back))
    assert _no_project_left(summary)


def test_a_missing_image_is_one_line_and_exit_code_2(tmp_path):
    require_engine()
    run = subprocess.run([sys.executable, "-m", "common.cli", "compose", "--out", str(tmp_path / "run"),
                          "--image", "mts:no-such-image-here"], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert run.returncode == 2
    assert run.stderr.splitlines() == [
        "mts compose: no Docker image mts:no-such-image-here: bash docker/build.sh builds it "
        "(MTS_IMAGE=mts:no-such-image-here bash docker/build.sh for that tag)"]
    assert not (tmp_path / "run").exists()


def test_ctrl_c_takes_the_project_down(image, tmp_path):
    """SIGINT (Ctrl-C) mid-run: mts compose stops, says so, writes the summary and leaves no container, network
    or volume of its project behind."""
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "common.cli", "compose", "--out", str(out), "--image", image,
                             "--seed", "4", *_settings("max_steps=100000")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        give_up = time.monotonic() + RUN_TIMEOUT_S
        while proc.poll() is None and time.monotonic() < give_up:
            trace = out / "trace.jsonl"
            if trace.exists() and trace.read_text().count('{"type":"step"') >= 5:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert err.splitlines()[-1] == f"mts compose: stopped by SIGINT; the project {summary['compose_project']} is down"
    assert summary["interrupted"] is True and 5 <= summary["steps"] < 100000
    assert _no_project_left(summary)

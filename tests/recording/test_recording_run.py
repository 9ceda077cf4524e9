"""``mts run`` recordings: one part per process under one recording id, merged into what ``mts sim`` records.

Real OS processes over zenoh on loopback (``mts run`` picks a free port), each
started in its own session and killed with its group if a test fails; waits
are on readiness (trace lines, process exits) with generous timeouts.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from proc_groups import stop_groups
from rec_helpers import Recording, assert_beliefs_decode, config_json, mts_env

from common.cli.replay import recording_of
from common.contract import rundir
from common.contract.trace import read_trace
from common.recording import journal, recorder

pytestmark = pytest.mark.integration

XY_TOL = 1e-6  # positions are stored as float32
RUN_TIMEOUT_S = 600.0
READY_TIMEOUT_S = 180.0
# Phase 1 small enough for a test (the run and the sim share the table through the cache)
TRAINING = ("training.episodes=4", "training.steps=10", "training.belief_points=21")
# lookahead searchers negotiating one round, so decision values get recorded and compared
LOOKAHEAD = ("grid=[5,5]", "searchers.count=2", "negotiation_rounds=1", "max_steps=12", "alpha=0.05")
# greedy, weak sensors, tiny alpha: steps fast and does not detect within its steps
LONG = ("grid=[6,6]", "searchers.count=3", "searcher_policy=\"greedy\"", "target_policy=\"random\"",
        "searchers.pd=0.55", "searchers.pf=0.45", "alpha=0.01")
PROPERTIES = "/__properties"


def cell_xy(cell):
    return [cell[1] + 0.5, cell[0] + 0.5]


def mts_argv(*args: str, sets=()) -> list[str]:
    return [sys.executable, "-m", "common.cli", *args, *[x for s in (*TRAINING, *sets) for x in ("--set", s)]]


class Started:
    """Processes started by one test, each in its own session; ``cleanup`` kills every group left."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, argv: list[str], **kw) -> subprocess.Popen:
        p = subprocess.Popen(argv, env=mts_env(), stdin=subprocess.DEVNULL, start_new_session=True, text=True, **kw)
        self.procs.append(p)
        return p

    def run(self, argv: list[str]) -> subprocess.CompletedProcess:
        p = self.start(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = p.communicate(timeout=RUN_TIMEOUT_S)
        return subprocess.CompletedProcess(argv, p.returncode, out, err)

    def cleanup(self) -> None:
        stop_groups(self.procs)


@pytest.fixture
def started():
    s = Started()
    try:
        yield s
    finally:
        s.cleanup()


@pytest.fixture(scope="module")
def run_and_sim(tmp_path_factory):
    """The same config and seed through ``mts run`` (parts kept) and ``mts sim``."""
    base = tmp_path_factory.mktemp("run-and-sim")
    s = Started()
    try:
        sim = s.run(mts_argv("sim", "--quiet", "--out", str(base / "sim"), "--seed", "3", sets=LOOKAHEAD))
        assert sim.returncode == 0, sim.stderr
        run = s.run(mts_argv("run", "--out", str(base / "run"), "--seed", "3", "--keep-parts", sets=LOOKAHEAD))
        assert run.returncode == 0, run.stderr
    finally:
        s.cleanup()
    return base / "run", base / "sim", run.stdout


def components(rec: Recording) -> dict[tuple[str, str], list]:
    """(entity, component) -> its rows (step or None for static, value), for every non-property entity."""
    names: dict[str, set[str]] = {}
    for chunk in rec.chunks:
        if not chunk.entity_path.startswith(PROPERTIES):
            names.setdefault(chunk.entity_path, set()).update(
                n for n in chunk.to_record_batch().schema.names if ":" in n)
    return {(e, c): rec.rows(e, c) for e, cs in names.items() for c in cs}


def same(a, b) -> bool:
    """Equal, NaN equal to NaN (infeasible moves in the lookahead value squares are NaN)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    return a == b


def test_run_recording_equals_the_sims_entity_for_entity(run_and_sim):
    run_dir, sim_dir, _ = run_and_sim
    run, sim = Recording(run_dir / "recording.rrd"), Recording(sim_dir / "recording.rrd")
    got, want = components(run), components(sim)
    assert sorted(got) == sorted(want)
    assert any(e.startswith("/searchers/") for e, _ in want), "no lookahead values recorded: nothing compared"
    for key in sorted(want):
        assert same(got[key], want[key]), key
    assert config_json(run) == config_json(sim)
    # the only differences are per-process metadata (start time, row ids, log_time)
    assert len(run.reader.blueprints()) == len(sim.reader.blueprints()) == 1


def test_one_row_per_step_for_every_temporal_entity(run_and_sim):
    run_dir, _, _ = run_and_sim
    _, steps, end = read_trace(run_dir / "trace.jsonl")
    assert end is not None and len(steps) == end["steps"] >= 5
    rec = Recording(run_dir / "recording.rrd")
    every_step = ["/metrics/entropy", "/metrics/max_cell_entropy", "/metrics/alpha", "/world/belief/prior",
                  "/world/belief/posterior", "/world/target"] + [f"/world/searchers/{e['id']}"
                                                                  for e in steps[0]["searchers"]]
    for (entity, component), rows in components(rec).items():
        temporal = [t for t, _ in rows if t is not None]
        assert len(temporal) == len(set(temporal)), (entity, component)  # never two rows for one step
        assert set(temporal) <= set(range(len(steps))), (entity, component)
        if entity in every_step and temporal:
            assert sorted(temporal) == list(range(len(steps))), (entity, component)


def test_all_parts_and_the_merged_file_share_one_recording_id(run_and_sim):
    run_dir, _, stdout = run_and_sim
    summary = json.loads((run_dir / "summary.json").read_text())
    rid = summary["recording_id"]
    # every process says what its recording cost (a number, not asserted on: speed is mts bench's)
    cost = summary["recording_cost"]
    assert sorted(cost) == ["searcher 0", "searcher 1", "server", "target"]
    assert all(c["steps"] == len(read_trace(run_dir / "trace.jsonl")[1]) and c["cpu_ms_per_step"] > 0
               for c in cost.values())
    parts = sorted((run_dir / "recording").glob("*.rrd"))
    assert [p.name for p in parts] == ["searcher-0.rrd", "searcher-1.rrd", "server.rrd", "target.rrd"]
    for part in parts:
        assert [(s.application_id, s.recording_id) for s in Recording(part).recordings()] == [("mts", rid)], part
    merged = Recording(run_dir / "recording.rrd")
    assert [(s.kind, s.application_id, s.recording_id) for s in merged.recordings()] == [("recording", "mts", rid)]
    merged.reader.store()  # the merged file has a footer
    # each part holds only what its process knows
    server, target = Recording(run_dir / "recording" / "server.rrd"), Recording(run_dir / "recording" / "target.rrd")
    s0 = Recording(run_dir / "recording" / "searcher-0.rrd")
    logged = {e for e in server.entities() if not e.startswith(PROPERTIES)}
    assert {"/metrics/entropy", "/world/belief/posterior"} <= logged and not any("searchers" in e for e in logged)
    assert {e for e in target.entities() if not e.startswith(PROPERTIES)} == {"/world/target", "/world/target/track"}
    assert all("/searchers/0" in e for e in s0.entities() if not e.startswith(PROPERTIES))
    # the end-of-run message names the recording and how to open it
    assert f"recording {run_dir / 'recording.rrd'}; replay it with: mts replay {run_dir}" in stdout


def test_logged_values_equal_the_trace(run_and_sim):
    run_dir, _, _ = run_and_sim
    header, steps, _ = read_trace(run_dir / "trace.jsonl")
    rows, cols = header["config"]["grid"]
    rec = Recording(run_dir / "recording.rrd")
    for key in ("entropy", "max_cell_entropy"):
        logged = rec.temporal(f"/metrics/{key}", "Scalars:scalars")
        assert [logged[s["t"]][0] for s in steps] == [s[key] for s in steps]
    target = rec.temporal("/world/target", "Points2D:positions")
    for s in steps:
        np.testing.assert_allclose(target[s["t"]], [cell_xy(s["target"])], atol=XY_TOL)
        for entry in s["searchers"]:
            points = rec.temporal(f"/world/searchers/{entry['id']}", "Points2D:positions")
            np.testing.assert_allclose(points[s["t"]], [cell_xy(entry["pos"])], atol=XY_TOL)
    posterior = rec.temporal("/world/belief/posterior", "DepthImage:buffer")
    for s in steps:
        assert_beliefs_decode(np.asarray(posterior[s["t"]][0]).reshape(rows, cols), s["posterior"])


def test_a_sigkilled_searcher_keeps_its_flushed_steps(started, tmp_path):
    faults = tmp_path / "faults.toml"
    faults.write_text('[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 5\n')
    out = tmp_path / "run"
    run = started.run(mts_argv("run", "--quiet", "--out", str(out), "--faults", str(faults), "--seed", "4",
                               sets=(*LONG, "max_steps=15")))
    assert run.returncode == 0, run.stderr  # the run survived the kill it was given
    assert "no recording.rrd" not in run.stderr
    summary = json.loads((out / "summary.json").read_text())
    killed = next(p for p in summary["processes"] if p["role"] == "searcher" and p["id"] == 1)
    assert killed["exit_code"] == -9 and killed["killed_for_good"] is True
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 15
    rec = Recording(out / "recording.rrd")  # ... it was merged, the killed searcher's part included
    assert [s.recording_id for s in rec.recordings()] == [summary["recording_id"]]
    assert not (out / "recording").exists()

    # the killed searcher: a prefix of the steps, at least up to the one before its last report (it
    # flushes step t before it can report t + 1), each where the trace has it
    reported = [t for t, s in enumerate(steps) if next(e for e in s["searchers"] if e["id"] == 1)["obs"] is not None]
    points = rec.temporal("/world/searchers/1", "Points2D:positions")
    k = max(points)
    assert sorted(points) == list(range(k + 1))
    assert len(reported) >= 3 and k >= max(reported) - 1
    assert k < len(steps) - 1  # it stopped mid-run
    for t in reported:
        if t <= k:
            pos = next(e for e in steps[t]["searchers"] if e["id"] == 1)["pos"]
            np.testing.assert_allclose(points[t], [cell_xy(pos)], atol=XY_TOL)
    # The track is a prefix too. A SIGKILL can land while the last step's chunks are being written, so that
    # step may hold the point but not yet the track segment: the track ends at k or at k - 1.
    track = sorted(rec.temporal("/world/searchers/1/track", "LineStrips2D:strips"))
    assert track in (list(range(1, k + 1)), list(range(1, k)))

    # the rest of the run: every step, equal to the trace
    entropy = rec.temporal("/metrics/entropy", "Scalars:scalars")
    assert [entropy[t][0] for t in range(15)] == [s["entropy"] for s in steps]
    target = rec.temporal("/world/target", "Points2D:positions")
    for sid in (0, 2):
        points = rec.temporal(f"/world/searchers/{sid}", "Points2D:positions")
        assert sorted(points) == list(range(15))
    for s in steps:
        np.testing.assert_allclose(target[s["t"]], [cell_xy(s["target"])], atol=XY_TOL)
        for entry in s["searchers"]:
            if entry["id"] != 1:
                points = rec.temporal(f"/world/searchers/{entry['id']}", "Points2D:positions")
                np.testing.assert_allclose(points[s["t"]], [cell_xy(entry["pos"])], atol=XY_TOL)


def count_steps(trace: Path) -> int:
    try:
        with open(trace, encoding="utf-8") as handle:
            return sum(1 for line in handle if line.startswith('{"type":"step"') and line.endswith("\n"))
    except FileNotFoundError:
        return 0


def test_ctrl_c_still_merges_the_steps_so_far(started, tmp_path):
    out = tmp_path / "run"
    launcher = started.start(mts_argv("run", "--quiet", "--out", str(out), sets=(*LONG, "max_steps=1000000")),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    give_up = time.monotonic() + READY_TIMEOUT_S  # a bound on waiting for readiness, not a speed assertion
    while count_steps(out / "trace.jsonl") < 3:
        assert launcher.poll() is None, launcher.communicate()[1]
        assert time.monotonic() < give_up, "timed out waiting for three steps"
        time.sleep(0.05)
    os.kill(launcher.pid, signal.SIGINT)
    stdout, stderr = launcher.communicate(timeout=RUN_TIMEOUT_S)
    assert launcher.returncode == 128 + signal.SIGINT, stderr
    assert f"replay it with: mts replay {out}" in stdout
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is None and len(steps) >= 3
    rec = Recording(out / "recording.rrd")
    entropy = rec.temporal("/metrics/entropy", "Scalars:scalars")
    # the server logs a step right after its trace line: the last line may have missed its log
    assert sorted(entropy) == list(range(len(entropy))) and len(steps) - 1 <= len(entropy) <= len(steps)
    assert [entropy[t][0] for t in sorted(entropy)] == [s["entropy"] for s in steps[:len(entropy)]]
    # the target logs a step after it has sent its truth for it (one step behind the server at most), and
    # it moves for b(t + 1), which the server sends before its trace line of t: interrupted between that send
    # and the line, the server's last line is t - 1 while the target has logged t + 1 (two lines ahead)
    target = rec.temporal("/world/target", "Points2D:positions")
    assert sorted(target) == list(range(len(target))) and len(entropy) - 1 <= len(target) <= len(steps) + 2
    for t in target:
        if t < len(steps):
            np.testing.assert_allclose(target[t], [cell_xy(steps[t]["target"])], atol=XY_TOL)


def test_no_record_writes_no_recording(started, tmp_path):
    out = tmp_path / "run"
    run = started.run(mts_argv("run", "--out", str(out), "--no-record", sets=(*LONG, "max_steps=4")))
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in out.iterdir()) == ["logs", "summary.json", "trace.jsonl"]
    assert "recording_id" not in json.loads((out / "summary.json").read_text())
    assert f"run directory {out} (no recording: --no-record)" in run.stdout


def test_roles_started_by_hand_record_with_a_shared_id(started, tmp_path):
    """``--record DIR`` on each role, no recording id given: all derive it from the shared ``--run-id``;
    ``mts replay DIR`` would merge the parts (no launcher did)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    out, rid = tmp_path / "run", "by-hand-rec"
    sets = [x for s in (*TRAINING, *LONG, "searchers.count=2", "max_steps=5") for x in ("--set", s)]
    record = ["--run-id", rid, "--record", str(out)]
    env_free = {k: v for k, v in mts_env().items() if k != rundir.RECORDING_ID_ENV}
    procs = [subprocess.Popen([sys.executable, "-m", "server", "--out", str(out), "--listen", ep, *record, *sets],
                              env=env_free, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, start_new_session=True, text=True)]
    started.procs += procs
    for module in ("target", "searcher", "searcher"):
        p = subprocess.Popen([sys.executable, "-m", module, "--connect", ep, *record], env=env_free,
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             start_new_session=True, text=True)
        started.procs.append(p)
        procs.append(p)
    for p in procs:
        _, err = p.communicate(timeout=RUN_TIMEOUT_S)
        assert p.returncode == 0, err
    parts = sorted((out / "recording").glob("*.rrd"))
    assert [p.name for p in parts] == ["searcher-0.rrd", "searcher-1.rrd", "server.rrd", "target.rrd"]
    expected = rundir.recording_id_for(rid)
    assert [s.recording_id for s in Recording(out / "recording" / "server.rrd").recordings()] == [expected]
    for part in parts:  # a member's part is its journal until the merge (its header names the recording)
        if part.name != "server.rrd":
            assert part.stat().st_size == 0
            assert journal.records(recorder.journal_path(part))[0][0]["recording_id"] == expected, part
    merged = Recording(recording_of(out))
    _, steps, _ = read_trace(out / "trace.jsonl")
    assert [s.recording_id for s in merged.recordings()] == [expected]
    assert sorted(merged.temporal("/world/searchers/1", "Points2D:positions")) == list(range(len(steps))) == \
        list(range(5))


def test_an_unwritable_record_folder_is_one_clear_line(started, tmp_path):
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    server = started.start([sys.executable, "-m", "server", "--out", str(tmp_path / "run"), "--listen", ep,
                            "--record", str(not_a_folder), *[x for s in TRAINING for x in ("--set", s)]],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, err = server.communicate(timeout=RUN_TIMEOUT_S)
    assert server.returncode == 1
    assert err.strip().splitlines()[-1].startswith(f"server: cannot write the recording in {not_a_folder}: ")


@pytest.mark.parametrize("victim", ["server", "target"])
def test_a_restarted_role_records_on_into_the_same_recording(victim, started, tmp_path):
    """The restarted process records into a new part (the killed one's stays); the merged recording holds
    every step once per entity, as the trace has it."""
    faults = tmp_path / "faults.toml"
    faults.write_text(f'[[process]]\nrole = "{victim}"\nkill_at_step = 4\nrestart_after_s = 0.2\n')
    out = tmp_path / "run"
    run = started.run(mts_argv("run", "--quiet", "--out", str(out), "--faults", str(faults), "--seed", "4",
                               sets=(*LONG, "max_steps=15")))
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [p["exit_code"] for p in summary["processes"] if p["role"] == victim] == [-9, 0]
    _, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and len(steps) == 15
    rec = Recording(out / "recording.rrd")
    assert [s.recording_id for s in rec.recordings()] == [summary["recording_id"]]
    # A restarted process may log one step again: the server if it was killed between logging a step and
    # checkpointing it, the target (which logs its checkpoint's step on resuming) if it had logged it already.
    # Then that one step has two rows, with the same value.
    extra = 0
    for entity, component, expected in [
        ("/metrics/entropy", "Scalars:scalars", lambda s: [s["entropy"]]),
        ("/world/target", "Points2D:positions", lambda s: [cell_xy(s["target"])]),
    ]:
        rows = [(t, v) for t, v in rec.rows(entity, component) if t is not None]
        assert sorted({t for t, _ in rows}) == list(range(15)), entity
        extra += len(rows) - 15
        for t, value in rows:
            np.testing.assert_allclose(value, expected(steps[t]), atol=XY_TOL)
    assert extra in (0, 1)

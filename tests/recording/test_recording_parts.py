"""Several processes, one recording: part files with a shared id, merged, including a SIGKILLed part."""

import os
import signal
import subprocess
import sys

import msgpack
import numpy as np
import pytest
from proc_groups import stop_groups
from rec_helpers import HERE, Recording, assert_beliefs_decode, mts_env
from role_proc import belief, position

from common.contract import rundir
from common.errors import RunError
from common.recording import files, journal, recorder

RID = "run-parts-test-0001"


def start_role(run_dir, role, role_id, steps, *extra):
    env = mts_env(**{rundir.RECORDING_ID_ENV: RID})
    return subprocess.Popen(
        [sys.executable, str(HERE / "role_proc.py"), str(run_dir), role, str(role_id), str(steps), *extra],
        env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )


@pytest.fixture
def procs():
    started = []
    yield started
    stop_groups(started)


def wait_for_line(proc, line):
    """Read the child's stdout until ``line`` (readiness), failing if it exits first."""
    for got in proc.stdout:
        if got.strip() == line:
            return
    raise AssertionError(f"process ended (exit {proc.wait()}) before printing {line!r}: {proc.stderr.read()}")


@pytest.mark.integration
def test_parts_share_one_id_and_merge_even_after_sigkill(tmp_path, procs):
    server = start_role(tmp_path, "server", 0, 6)
    target = start_role(tmp_path, "target", 0, 6)
    searcher = start_role(tmp_path, "searcher", 1, 100, "--hang-after", "3")
    procs += [server, target, searcher]
    wait_for_line(searcher, "flushed 3")
    os.killpg(searcher.pid, signal.SIGKILL)  # after its flush of step 3: no footer, no close
    assert searcher.wait() == -signal.SIGKILL
    for p in (server, target):
        out, err = p.communicate()
        assert p.returncode == 0, err
        assert out.strip().endswith("closed")

    parts = sorted((tmp_path / "recording").glob("*.rrd"))
    assert [p.name for p in parts] == ["searcher-1.rrd", "server.rrd", "target.rrd"]
    # the killed searcher's steps are in its journal (its part is empty until its first checkpoint)
    assert (tmp_path / "recording" / "searcher-1.rrd.journal").stat().st_size > 0
    for part in parts:
        if part.stat().st_size > 0:
            assert [(s.application_id, s.recording_id) for s in Recording(part).recordings()] == [("mts", RID)]

    merged = files.merge_recordings(parts, tmp_path / "recording.rrd")
    rec = Recording(merged)
    assert [(s.kind, s.recording_id) for s in rec.recordings()] == [("recording", RID)]
    assert len(rec.reader.blueprints()) == 1  # only the server embeds the layout
    rec.reader.store()  # the merged file has a footer

    # the killed searcher: exactly the steps it flushed, with its values
    points = rec.temporal("/world/searchers/1", "Points2D:positions")
    assert sorted(points) == [0, 1, 2, 3]
    for t, xy in points.items():
        r, c = position("searcher", 1, t)
        np.testing.assert_allclose(xy, [[c + 0.5, r + 0.5]])
    assert sorted(rec.temporal("/world/searchers/1/track", "LineStrips2D:strips")) == [1, 2, 3]
    values = rec.temporal("/searchers/1/value", "Scalars:scalars")
    assert {t: v[0] for t, v in values.items()} == {0: 0.0, 1: 1.0, 2: 2.0, 3: 3.0}
    # the server and the target: all their steps
    entropy = rec.temporal("/metrics/entropy", "Scalars:scalars")
    assert {t: v[0] for t, v in entropy.items()} == {t: 10.0 - t for t in range(6)}
    posterior = rec.temporal("/world/belief/posterior", "DepthImage:buffer")
    for t in range(6):
        assert_beliefs_decode(np.asarray(posterior[t][0]).reshape(4, 6), belief(t + 1))
    target = rec.temporal("/world/target", "Points2D:positions")
    assert sorted(target) == list(range(6))
    assert "/events/detection" not in rec.entities()


def test_part_path_never_overwrites_a_previous_incarnation(tmp_path):
    first = files.part_path(tmp_path, "searcher", 2)
    assert first == tmp_path / "recording" / "searcher-2.rrd"
    first.write_bytes(b"")
    second = files.part_path(tmp_path, "searcher", 2)
    assert second.name == "searcher-2.1.rrd"
    assert files.part_path(tmp_path, "server").name == "server.rrd"
    with pytest.raises(ValueError):
        files.part_path(tmp_path, "intruder")


def _one_part(tmp_path, name, steps):
    config = {"grid": [3, 3], "sensing_radius": 1, "searcher_mobility": 1, "alpha": 0.4, "seed": 0,
              "searchers": [{"id": 0, "pd": 0.8, "pf": 0.1}]}
    with recorder.Recorder(tmp_path / name, recording_id=RID, role="target", config=config) as rec:
        for t in range(steps):
            rec.target_step(t, position=(t % 3, 1))
    return tmp_path / name


@pytest.mark.integration
def test_merge_skips_empty_parts_and_can_remove_the_parts(tmp_path):
    (tmp_path / "recording").mkdir()
    part = _one_part(tmp_path / "recording", "target.rrd", 4)
    empty = tmp_path / "recording" / "searcher-0.rrd"
    empty.write_bytes(b"")  # a process killed before it wrote anything
    out = files.merge_recordings([part, empty], tmp_path / "recording.rrd", remove_parts=True)
    assert sorted(Recording(out).temporal("/world/target", "Points2D:positions")) == [0, 1, 2, 3]
    assert not (tmp_path / "recording").exists()


@pytest.mark.integration
def test_merge_errors_name_the_problem(tmp_path):
    with pytest.raises(RunError, match="not found"):
        files.merge_recordings([tmp_path / "nope.rrd"], tmp_path / "out.rrd")
    empty = tmp_path / "empty.rrd"
    empty.write_bytes(b"")
    with pytest.raises(RunError, match="all empty"):
        files.merge_recordings([empty], tmp_path / "out.rrd")
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"this is not a rerun file" * 8)
    with pytest.raises(RunError, match="RRD"):
        files.merge_recordings([garbage], tmp_path / "out.rrd")
    assert not (tmp_path / "out.rrd").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left behind


@pytest.mark.integration
def test_importing_the_recorder_leaves_no_rust_log_and_prints_no_footer_warning(tmp_path):
    env = mts_env()
    env.pop("RUST_LOG", None)
    code = (
        "import os; from common.recording import recorder; assert 'RUST_LOG' not in os.environ\n"
        "cfg = {'grid': [3, 3], 'sensing_radius': 1, 'searcher_mobility': 1, 'alpha': 0.4, 'seed': 0,"
        " 'searchers': [{'id': 0, 'pd': 0.8, 'pf': 0.1}]}\n"
        f"rec = recorder.Recorder({str(tmp_path / 'p.rrd')!r}, recording_id='x', role='target', config=cfg)\n"
        "rec.target_step(0, position=(1, 1)); rec.flush(); rec.close()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert sorted(Recording(tmp_path / "p.rrd").temporal("/world/target", "Points2D:positions")) == [0]


@pytest.mark.integration
def test_a_checkpoint_bounds_the_journal_and_a_kill_keeps_every_step_once(tmp_path):
    """Checkpoints every 2 steps: after step 6 the journal holds the steps since the checkpoint before the
    last (4, 5, 6), not all of them; the process killed there (no close) merges to every step once."""
    part = tmp_path / "recording" / "target.rrd"
    code = (
        "import os; from common.recording import recorder\n"
        "cfg = {'grid': [3, 3], 'sensing_radius': 1, 'searcher_mobility': 1, 'alpha': 0.4, 'seed': 0,"
        " 'searchers': [{'id': 0, 'pd': 0.8, 'pf': 0.1}]}\n"
        f"rec = recorder.Recorder({str(part)!r}, recording_id='x', role='target', config=cfg, checkpoint_steps=2)\n"
        "for t in range(7):\n"
        "    rec.target_step(t, position=(t % 3, 1)); rec.flush()\n"
        "os._exit(0)\n"  # killed: no close, no footer, the journal left
    )
    proc = subprocess.run([sys.executable, "-c", code], env=mts_env(), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    found = journal.records(recorder.journal_path(part))
    assert found[0][0]["role"] == "target"
    assert sorted({row[1] for record in found[1:] for row in record}) == [4, 5, 6]
    out = files.merge_recordings([part], tmp_path / "recording.rrd", remove_parts=True)
    rec = Recording(out)
    assert sorted(rec.temporal("/world/target", "Points2D:positions")) == list(range(7))
    assert sorted(rec.temporal("/world/target/track", "LineStrips2D:strips")) == list(range(1, 7))


def test_the_columns_built_from_numpy_equal_reruns_own():
    """:func:`recorder.fast_columns` gives the very Arrow data of rerun's ``.columns()`` for every row kind."""
    rng = np.random.default_rng(0)
    n = 5
    rows = {"image": [[rng.integers(0, 255, 6, dtype=np.uint8).tobytes(), 3, 2, [float(i), 200.0 + i]] for i in range(n)],
            "range": [[float(i), 100.0 + i] for i in range(n)], "scalar": [[i * 0.5] for i in range(n)],
            "box": [[1.0 + i, 2.0, 0.5, 0.25 * i] for i in range(n)], "agent": [[1.5 + i, 2.5] for i in range(n)],
            "point": [[1.5, 2.5 + i] for i in range(n)], "label": [[[1.5, 2.5 + i], f"x{i}"] for i in range(n)],
            "segment": [[0, i, 1, 1 + i] for i in range(n)],
            "text": [[f"t{i}", "INFO" if i % 2 else "WARN"] for i in range(n)],
            "tensor": [[np.arange(9, dtype=np.float32).tobytes(), 3] for _ in range(n)]}
    for kind, values in rows.items():
        slow, fast = list(recorder.columns(kind, values)), recorder.fast_columns(kind, values)
        assert [c.component_descriptor() for c in slow] == [c.component_descriptor() for c in fast], kind
        for a, b in zip(slow, fast):
            assert a.as_arrow_array().equals(b.as_arrow_array()), (kind, a.component_descriptor())


def test_the_columns_equal_reruns_own_from_a_journal_records_tuples_too():
    """A checkpoint builds its columns from the step records unpacked as tuples (:meth:`Recorder.checkpoint`)."""
    values = [[np.arange(6, dtype=np.uint8).tobytes(), 3, 2, [1.0, 200.0]], [bytes(6), 3, 2, [0.0, 16.0]]]
    unpacked = msgpack.unpackb(msgpack.packb(values, use_bin_type=True), raw=False, use_list=False)
    for kind, rows in {"image": values, "box": [[1.0, 2.0, 0.5, 0.5], [2, 3, 1, 1]], "label": [[[1.5, 2.5], "x"]]}.items():
        tuples = msgpack.unpackb(msgpack.packb(rows, use_bin_type=True), raw=False, use_list=False)
        for a, b in zip(recorder.columns(kind, rows), recorder.fast_columns(kind, tuples)):
            assert a.as_arrow_array().equals(b.as_arrow_array()), kind
    assert isinstance(unpacked[0], tuple)


def test_the_streams_opening_logs_the_styles_so_no_step_does(tmp_path):
    """After :meth:`Recorder.open` of ``mts sim``'s recorder, its steps and checkpoints log no style (the lookahead
    plots aside): what is logged once is logged before the first step."""
    cfg = {"grid": [4, 4], "sensing_radius": 1, "searcher_mobility": 1, "alpha": 0.4, "seed": 0,
           "searchers": [{"id": 0, "pd": 0.8, "pf": 0.1}, {"id": 1, "pd": 0.8, "pf": 0.1}]}
    rec = recorder.Recorder(tmp_path / "sim.rrd", recording_id="x", role="sim", config=cfg, checkpoint_steps=2)
    rec.open()
    logged = []
    log = rec.stream.log
    rec.stream.log = lambda entity, *a, **k: (logged.append(entity), log(entity, *a, **k))
    prior = np.full((4, 4), 1 / 16).tolist()
    for t in range(5):
        rec.sim_step({"t": t, "prior": prior, "posterior": prior, "entropy": 3.0, "max_cell_entropy": 0.3,
                      "argmax": [1, 1], "target": [2, t % 4], "detected": False, "peak": [1, 1],
                      "searchers": [{"id": 0, "pos": [0, t % 4]}, {"id": 1, "pos": [3, t % 4]}]})
        rec.flush()
    rec.close()
    assert rec.checkpoints == 3 and logged == []
    out = Recording(files.merge_recordings([rec.path], tmp_path / "recording.rrd"))
    assert sorted(out.temporal("/world/searchers/1/track", "LineStrips2D:strips")) == [1, 2, 3, 4]
    assert "Ellipses2D:colors" in out.components("/world/searchers/1")  # its rings' style, static


def test_a_members_mapped_journal_survives_a_kill_and_is_cut_to_its_records_at_close(tmp_path):
    """A member's journal goes through a memory map (:class:`recorder.MappedJournal`): killed with no close, the file
    holds every flushed step and then zeros, which the reader stops at; the merge has every step once. Closed, the
    file is its records and nothing after."""
    part = tmp_path / "recording" / "searcher-0.rrd"
    code = (
        "import os, sys; from common.recording import recorder\n"
        "cfg = {'grid': [3, 3], 'sensing_radius': 1, 'searcher_mobility': 1, 'alpha': 0.4, 'seed': 0,"
        " 'searchers': [{'id': 0, 'pd': 0.8, 'pf': 0.1}]}\n"
        f"rec = recorder.Recorder({str(part)!r}, recording_id='x', role='searcher', role_id=0, config=cfg,"
        " checkpoint_steps=None)\n"
        "for t in range(2000):\n"  # about 90 kB: past the first 64 kB chunk, so the map grows
        "    rec.searcher_step(t, searcher_id=0, position=(t % 3, 1), values={(0, 0): 1.0 * t, (1, 0): 2.5}); rec.flush()\n"
        "if sys.argv[1] == 'kill':\n"
        "    os._exit(0)\n"
        "rec.close()\n"
    )
    for how in ("kill", "close"):
        proc = subprocess.run([sys.executable, "-c", code, how], env=mts_env(), capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        path = recorder.journal_path(part)
        found = journal.records(path)
        assert found[0][0]["role"] == "searcher" and [record[0][2] for record in found[1:]] == list(range(2000)), how
        used = sum(4 + len(msgpack.packb(r, use_bin_type=True)) for r in found)
        size = path.stat().st_size
        assert (size > used and path.read_bytes()[used:] == bytes(size - used)) if how == "kill" else size == used
    out = Recording(files.merge_recordings([part], tmp_path / "recording.rrd", remove_parts=True))
    assert sorted(out.temporal("/world/searchers/0", "Points2D:positions")) == list(range(2000))
    assert sorted(out.temporal("/searchers/0/value", "Scalars:scalars")) == list(range(2000))

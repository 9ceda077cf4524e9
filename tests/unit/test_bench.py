"""``mts bench``: the smallest row for real through the CLI, its JSON, and the error and skip paths.

No timing thresholds: speed is what the bench reports, never what a test asserts.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from common.bench import report, runner
from common.bench.rows import FLOOR_MODES, FULL_ONLY, ROWS, SHORT_PHASE1, overrides, select_rows, sim_row_of
from common.cli import bench

KEYS = {"name", "mode", "grid", "searchers", "steps", "ms_per_step", "peak_rss_mb",
        "cpu_ms_per_step", "decision_ms_per_searcher", "decision_ms_per_step"}


def _mts(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "common.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.integration
def test_smallest_row_through_the_cli(tmp_path):
    out = tmp_path / "bench.json"
    proc = _mts("bench", "--quick", "--only", "sim-10x10-m3", "--steps", "4", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(out.read_text(encoding="utf-8"))
    assert isinstance(rows, list) and len(rows) == 1
    row = rows[0]
    assert set(row) >= KEYS
    assert (row["name"], row["mode"], row["grid"], row["searchers"], row["steps"]) == ("sim-10x10-m3", "sim", [10, 10], 3, 4)
    for key in ("ms_per_step", "peak_rss_mb", "cpu_ms_per_step", "decision_ms_per_searcher", "decision_ms_per_step",
                "model_ms_per_step", "trace_ms_per_step"):
        assert isinstance(row[key], float) and row[key] > 0.0, key
    assert "sim-10x10-m3" in proc.stdout  # the table


@pytest.mark.integration
def test_unknown_row_is_a_one_line_error():
    proc = _mts("bench", "--only", "no-such-row")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-row" in lines[0] and "sim-10x10-m3" in lines[0]


def test_run_row_is_skipped_with_the_reason_when_mts_run_is_missing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench, "run_available", lambda: (False, "`mts run` is not registered"))
    out = tmp_path / "bench.json"
    args = argparse.Namespace(quick=True, json=str(out), png=None, only=["run-10x10-m3"], steps=None, repeat=1)
    assert bench.main(args) == 0
    assert "run row skipped: `mts run` is not registered" in capsys.readouterr().out
    assert json.loads(out.read_text(encoding="utf-8")) == []


def test_run_available_follows_the_command_list(monkeypatch):
    from common import cli

    monkeypatch.setattr(cli, "COMMANDS", ("sim",))
    assert bench.run_available()[0] is False
    monkeypatch.setattr(cli, "COMMANDS", ("sim", "run"))
    assert bench.run_available() == (True, "")


@pytest.mark.integration
def test_repeat_reports_the_median_run_of_each_row(tmp_path):
    out = tmp_path / "bench.json"
    proc = _mts("bench", "--only", "sim-10x10-m3", "--steps", "3", "--repeat", "3", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("sim-10x10-m3 ... done") == 3  # one progress line per measurement
    (row,) = json.loads(out.read_text(encoding="utf-8"))
    runs = row["ms_per_step_runs"]
    assert len(runs) == 3 and runs == sorted(runs)
    assert row["ms_per_step"] == runs[1]


def test_median_run_takes_the_lower_middle_and_keeps_single_runs_as_they_are():
    measured = [{"name": "r", "ms_per_step": v, "other": v * 10} for v in (4.0, 1.0, 3.0, 2.0)]
    row = runner.median_run(measured)
    assert (row["ms_per_step"], row["other"], row["ms_per_step_runs"]) == (2.0, 20.0, [1.0, 2.0, 3.0, 4.0])
    assert runner.median_run(measured[:1]) == measured[0]


@pytest.mark.integration
def test_repeat_below_one_is_a_one_line_error():
    proc = _mts("bench", "--only", "sim-10x10-m3", "--repeat", "0")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["mts bench: invalid --repeat 0: must be an integer >= 1"]


# ---------------------------------------------------------------- the rows at scale, the columns, the figure

SCALE_ROWS = {  # name -> (mode, side, m)
    "run-32x32-m8": ("run", 32, 8), "run-64x64-m16": ("run", 64, 16), "run-128x128-m32": ("run", 128, 32),
    "sim-256x256-m64": ("sim", 256, 64), "run-256x256-m64": ("run", 256, 64),
    "floor-10x10-m3": ("floor", 10, 3), "floor-128x128-m32": ("floor", 128, 32),
    "checked-10x10-m3": ("checked", 10, 3),
}


def test_the_rows_at_scale_exist_with_their_modes_and_sim_rows():
    for name, (mode, side, m) in SCALE_ROWS.items():
        row_mode, row_side, row_m, steps, _, extra = ROWS[name]
        assert (row_mode, row_side, row_m) == (mode, side, m), name
        assert steps >= 1, name
        if side > 10:
            assert set(SHORT_PHASE1) <= set(extra), name  # only the step cost is measured there
    for name, (mode, *_) in ROWS.items():
        if mode in ("run", *FLOOR_MODES):  # every run and floor row has its sim row for its ratio
            sim = sim_row_of(name)
            assert ROWS[sim][0] == "sim" and ROWS[sim][1:3] == ROWS[name][1:3], name
        if mode == "checked":  # ... and a checked floor its floor row
            assert ROWS[sim_row_of(name, "floor")][0] == "floor", name
    assert sim_row_of("floor-128x128-m32") == "sim-128x128-m32"
    assert sim_row_of("checked-10x10-m3", "floor") == "floor-10x10-m3"


def test_quick_mode_skips_the_256_rows_with_a_note(monkeypatch):
    names, notes = select_rows([], quick=True, run=(True, ""))
    assert not set(FULL_ONLY) & set(names)
    assert set(names) == set(ROWS) - set(FULL_ONLY)
    assert len(notes) == 1 and all(name in notes[0] for name in FULL_ONLY) and "--quick" in notes[0]
    names, notes = select_rows(["sim-256x256-m64", "sim-10x10-m3"], quick=True, run=(True, ""))
    assert names == ["sim-10x10-m3"] and "sim-256x256-m64" in notes[0]
    names, notes = select_rows([], quick=False, run=(True, ""))
    assert names == list(ROWS) and notes == []


def _fabricated_rows() -> list[dict]:
    rows = []
    for side, m, sim_ms, run_ms, floor_ms in ((10, 3, 3.0, 5.5, 4.3), (32, 8, 8.8, 20.0, None),
                                                 (128, 32, 52.6, 110.0, 80.0), (256, 64, 120.0, 260.0, None)):
        size = f"{side}x{side}-m{m}"
        common = {"grid": [side, side], "searchers": m, "steps": 5, "cpu_ms_per_step": 1.0, "peak_rss_mb": 90.0,
                  "decision_ms_per_searcher": 0.5}
        rows.append({"name": f"sim-{size}", "mode": "sim", "ms_per_step": sim_ms, **common})
        message_fields = {"messages_per_step": 4.0 * m, "bytes_per_step": 1234.0 * m, "neighbours_per_searcher": 1.9,
                          "received_per_searcher_per_step": 3.93, "kb_received_per_searcher_per_step": 0.876}
        rows.append({"name": f"run-{size}", "mode": "run", "ms_per_step": run_ms, "startup_s": 12.34,
                     "decision_cpu_ms_per_searcher": 0.4, **message_fields, **common})
        if floor_ms is not None:
            rows.append({"name": f"floor-{size}", "mode": "run", "ms_per_step": floor_ms, "startup_s": 3.21,
                         **message_fields, **common})
    return rows


def test_the_table_shows_messages_taken_in_per_searcher_and_the_start_up():
    rows = _fabricated_rows()
    by_name = {r["name"]: r for r in rows}
    report.ratio_notes(by_name)
    table = report.table(rows).splitlines()
    head = table[0].split("  ")
    for column in ("recv/searcher", "kB/searcher", "start s", "x sim", "RSS MB"):
        assert column in [h.strip() for h in head if h.strip()], column
    run = next(line for line in table if line.startswith("run-128x128-m32"))
    assert "3.93" in run and "0.88" in run and "12.3" in run and "2.09" in run  # 110 / 52.6
    sim = next(line for line in table if line.startswith("sim-128x128-m32"))
    assert "3.93" not in sim and sim.count(" - ") >= 3  # a sim row takes no messages in


def test_every_run_and_floor_row_gets_its_ratio_over_its_sim_row():
    rows = _fabricated_rows()
    by_name = {r["name"]: r for r in rows}
    notes = report.ratio_notes(by_name)
    assert by_name["run-32x32-m8"]["overhead_vs_sim"] == 20.0 / 8.8
    assert by_name["floor-128x128-m32"]["overhead_vs_sim"] == 80.0 / 52.6
    assert by_name["run-128x128-m32"]["overhead_vs_floor"] == 110.0 / 80.0
    assert by_name["run-10x10-m3"]["overhead_vs_floor"] == 5.5 / 4.3
    assert "overhead_vs_floor" not in by_name["run-256x256-m64"] and "overhead_vs_sim" not in by_name["sim-10x10-m3"]
    assert len(notes) == 6 and any("256x256 m=64" in n for n in notes)
    # the checked floor: its ratio over the floor (what validation costs), and the run's over it
    by_name["checked-10x10-m3"] = {**by_name["floor-10x10-m3"], "name": "checked-10x10-m3", "ms_per_step": 4.6}
    notes = report.ratio_notes(by_name)
    assert by_name["checked-10x10-m3"]["overhead_vs_floor"] == 4.6 / 4.3
    assert by_name["run-10x10-m3"]["overhead_vs_checked"] == 5.5 / 4.6
    assert any(n.startswith("checked floor / mts sim (10x10 m=3)") and "validation costs 0.30 ms" in n for n in notes)
    assert "overhead_vs_checked" not in by_name["run-128x128-m32"]
    del by_name["sim-32x32-m8"]
    by_name["run-32x32-m8"].pop("overhead_vs_sim")
    report.ratio_notes(by_name)
    assert "overhead_vs_sim" not in by_name["run-32x32-m8"]  # no sim row, no ratio


def test_the_figure_is_a_png(tmp_path):
    from common.bench.plot import plot

    out = plot(_fabricated_rows(), tmp_path / "figures" / "bench.png")
    data = out.read_bytes()
    assert out == tmp_path / "figures" / "bench.png" and len(data) > 1000
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    empty = plot([{"name": "phase1-10x10", "mode": "sim", "grid": [10, 10], "searchers": 3, "ms_per_step": 1.0}],
                 tmp_path / "empty.png")
    assert empty.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # no sim, run or floor rows: still a figure


def _floor_plan_128():
    from common.bench.floor import Plan
    from common.contract import configfile

    return Plan(configfile.load(None, overrides=overrides("floor-128x128-m32", 30)))


def test_the_floor_sends_what_the_server_sends_at_128x128_m32():
    from common.contract.messages import Belief, TargetBelief, check_belief, check_target_belief, check_window
    from common.model.agents import initial_positions
    from common.model.geometry import window
    from common.model.neighbours import neighbour_sets, radii_of

    plan = _floor_plan_128()
    config = plan.config
    shape = tuple(config["grid"])
    start = initial_positions(config)
    decision_radius, belief_radius = radii_of(config)
    ids = sorted(start)
    assert len(ids) == 32 and shape == (128, 128)
    for t in (0, 1, 2, 29):
        known = {j: (max(t - 1, 0), start[j]) for j in ids}  # reported at t - 1, from the start position
        peers = neighbour_sets(known, horizon=t - 1, radius=decision_radius, mobility=config["searcher_mobility"])
        send_to = neighbour_sets(known, horizon=t, radius=decision_radius, mobility=config["searcher_mobility"])
        for j in ids:
            msg = Belief.from_msgpack(plan.belief(j, t).to_msgpack())  # a valid v2 message
            check_belief(msg, shape=shape, target_mobility=config["target_mobility"], ids=ids, searcher_id=j)
            check_window(msg, position=start[j], radius=belief_radius, shape=shape)
            rows, cols = window(start[j], belief_radius, shape)
            assert msg.t == t and msg.origin == (rows.start, cols.start)
            assert msg.prior.shape == (rows.stop - rows.start, cols.stop - cols.start)
            assert msg.peers == tuple((k, *start[k]) for k in peers[j])
            assert msg.send_to == send_to[j]
            assert plan.waits_for(j, t) == (() if t == 0 else tuple(k for k in peers[j] if k in plan.send_to(j, t - 1)))
        target = TargetBelief.from_msgpack(plan.target_belief(t).to_msgpack())
        check_target_belief(target, shape=shape, ids=ids, needs_prior=True)
        assert target.prior.shape == shape  # the learned target (the default) reads the whole prior
    assert config["target_policy"] == "learned"
    # a team spread along the first row: the inner searchers have a neighbour on each side
    assert max(len(plan.send_to(j, 1)) for j in ids) == 2 and 1.9 < plan.mean_neighbours() < 2.0
    # the coverage goes back along the same sets: whom j sends to send to j
    assert all(j in plan.send_to(k, 1) for j in ids for k in plan.send_to(j, 1))


def test_the_floor_plan_matches_server_broadcast_itself():
    """The server's broadcast on a server whose searchers all reported from their start positions at t - 1."""
    from types import SimpleNamespace

    from common.contract.keys import Keys
    from server.broadcast import Broadcaster

    plan = _floor_plan_128()
    keys = Keys("floor")
    sent: dict = {}
    node = SimpleNamespace(keys=keys, publish=lambda key, message, channel=None: sent.__setitem__(key, message))
    for t in (0, 1, 5):
        sent.clear()
        known = plan.known(t)
        Broadcaster(node, plan.config).send(t, {j: known[j] for j in sorted(known)}, prior=plan.prior, pi=plan.pi)
        assert set(sent) == {keys.belief(j) for j in plan.ids} | {keys.target_belief}
        for j in plan.ids:
            ours, theirs = plan.belief(j, t), sent[keys.belief(j)]
            assert ours.to_msgpack() == theirs, (t, j)  # the server publishes each belief's encoding
        assert plan.target_belief(t).to_msgpack() == sent[keys.target_belief]


@pytest.mark.integration
def test_the_floor_row_through_the_cli(tmp_path):
    out = tmp_path / "bench.json"
    proc = _mts("bench", "--only", "floor-10x10-m3", "--steps", "3", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(out.read_text(encoding="utf-8"))
    assert (row["name"], row["mode"], row["steps"], row["processes"]) == ("floor-10x10-m3", "run", 3, 5)
    # each searcher takes its belief, its presence answer and a neighbour's coverage (or two) per step
    assert 2.0 < row["received_per_searcher_per_step"] < 6.0
    assert row["kb_received_per_searcher_per_step"] > 0.0 and row["startup_s"] > 0.0
    assert (tmp_path / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the figure beside the JSON
    assert "recv/searcher" in proc.stdout


def test_a_failed_row_is_a_note_and_the_others_are_still_reported(tmp_path, monkeypatch, capsys):
    from common.errors import RunError

    fabricated = {r["name"]: r for r in _fabricated_rows()}

    def child(name, *, quick, steps, work=None):
        if name == "run-256x256-m64":
            raise RunError(f"bench row {name} failed (exit 2): no target joined")
        return fabricated[name]

    monkeypatch.setattr(runner, "_child", child)
    monkeypatch.setattr(bench, "run_available", lambda: (True, ""))
    out = tmp_path / "bench.json"
    args = argparse.Namespace(quick=False, json=str(out), png=None, steps=3, repeat=1,
                              only=["sim-256x256-m64", "run-256x256-m64", "sim-128x128-m32", "run-128x128-m32"])
    assert bench.main(args) == 1  # a run failure (2 is bad input)
    captured = capsys.readouterr()
    assert "bench row run-256x256-m64 failed (exit 2): no target joined (no measurement of it)" in captured.out
    assert "run-128x128-m32" in captured.out and "1 row(s) failed: run-256x256-m64" in captured.err
    rows = json.loads(out.read_text(encoding="utf-8"))
    assert [r["name"] for r in rows] == ["sim-256x256-m64", "sim-128x128-m32", "run-128x128-m32"]
    assert rows[2]["overhead_vs_sim"] == 110.0 / 52.6
    assert (tmp_path / "bench.png").stat().st_size > 0


def test_the_checked_floor_reads_each_message_as_the_roles_do():
    """The checked floor's reader decodes and validates with the roles' checks: the same ``t`` as the floor's
    for its valid messages, a :class:`DecodeError` for one a role would refuse (the floor reads ``t`` only)."""
    import pytest

    from common.bench.floor import Plan, reader_of
    from common.contract import configfile
    from common.contract.keys import Keys
    from common.contract.messages import Coverage, Report, SenseQuery, SenseReply, Truth
    from common.errors import DecodeError

    plan = Plan(configfile.load(None, overrides=overrides("checked-10x10-m3", 5)))
    keys = Keys("floor")
    floor, checked = reader_of(plan, keys, checked=False), reader_of(plan, keys, checked=True)
    j, k = plan.ids[0], plan.send_to(plan.ids[0], 3)[0]
    pos, cells = plan.start[j], plan.cells[j]
    report = Report(t=3, id=j, pos=pos, bits=(0,) * len(cells)).to_msgpack()
    coverage = Coverage(t=3, id=k, round=plan.final_round, pos=plan.start[k]).to_msgpack()
    query = SenseQuery(t=3, id=j, pos=pos, cells=cells).to_msgpack()
    for reader in (floor, checked):
        assert reader.belief(j, plan.belief(j, 3).to_msgpack()) == 3
        assert reader.target_belief(plan.target_belief(3).to_msgpack()) == 3
        assert reader.report(keys.report(j), report) == 3
        assert reader.coverage(j, keys.coverage(k, j), coverage) == (3, k)
        assert reader.sense_query(keys.sense(j), query) == (3, j)
        assert reader.truth(Truth(t=3, pos=(0, 0)).to_msgpack()) == 3
        reader.sense_reply(j, 3, SenseReply(t=3, id=j, presence=(0,) * len(cells)).to_msgpack())
    # what a role refuses: a report under another searcher's key, a move too far, a query off the coverage square,
    # an answer with too few cells, a belief that does not hold the receiver's decision window
    rows, cols = plan.shape
    far = max(((r, c) for r in (0, rows - 1) for c in (0, cols - 1)),  # on the grid, beyond a step's move from k
              key=lambda cell: max(abs(cell[0] - plan.start[k][0]), abs(cell[1] - plan.start[k][1])))
    assert max(abs(far[0] - plan.start[k][0]), abs(far[1] - plan.start[k][1])) > plan.mobility
    refused = [
        lambda r: r.report(keys.report(k), report),
        lambda r: r.coverage(j, keys.coverage(k, j), Coverage(t=3, id=k, round=plan.final_round, pos=far).to_msgpack()),
        lambda r: r.sense_query(keys.sense(j), SenseQuery(t=3, id=j, pos=pos, cells=cells[1:]).to_msgpack()),
        lambda r: r.sense_query(keys.sense(k), query),  # on another searcher's sense key
        lambda r: r.sense_reply(j, 3, SenseReply(t=3, id=j, presence=(0,)).to_msgpack()),
        lambda r: r.belief(k, plan.belief(j, 3).to_msgpack()),
    ]
    for read in refused:
        read(floor)  # the floor reads t only
        with pytest.raises(DecodeError):
            read(checked)

"""``mts bench``'s run row for real: N + 2 processes, their summary and the searchers' stats read back.

No timing thresholds: the test checks what the row reports, not how fast it is.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from common.bench.floor import Plan
from common.bench.measure import measure_row
from common.bench.rows import FLOOR_WORK, ROWS, overrides
from common.contract import configfile

pytestmark = pytest.mark.integration


def test_run_row_reports_decisions_and_traffic_over_processes():
    steps = 6
    row = measure_row("run-10x10-m3", quick=True, steps=steps)
    assert (row["name"], row["mode"], row["steps"], row["processes"]) == ("run-10x10-m3", "run", steps, 5)
    for key in ("ms_per_step", "cpu_ms_per_step", "decision_ms_per_searcher", "decision_cpu_ms_per_searcher",
                "decision_ms_per_step"):
        assert isinstance(row[key], float) and row[key] > 0.0, key
    # the roles' CPU during the steps holds at least the searchers' deciding threads' CPU
    assert 3 * row["decision_cpu_ms_per_searcher"] <= row["cpu_ms_per_step"] <= row["ms_per_step"] * os.cpu_count()
    # 3 searchers decide at every step but the first, in parallel processes
    assert row["decision_ms_per_step"] == pytest.approx(3 * row["decision_ms_per_searcher"])
    # per step at least: the broadcast, and per searcher a sense query, its answer and a report
    assert row["messages_per_step"] >= 1 + 3 * 3
    side = ROWS["run-10x10-m3"][1]
    assert row["bytes_per_step"] >= 8 * side * side  # the learned target's prior alone
    json.dumps(row)  # the --json output


def test_floor_row_plays_the_protocol_with_the_sim_rows_work():
    steps = 8
    work = {"model_ms_per_step": 2.0, "decision_ms_per_step": 1.5, "decision_ms_per_searcher": 0.5,
            "trace_ms_per_step": 0.25}
    row = measure_row("floor-10x10-m3", quick=True, steps=steps, work=work)
    assert (row["name"], row["mode"], row["steps"], row["processes"]) == ("floor-10x10-m3", "run", steps, 5)
    assert row["work"] == work
    # exactly the run row's messages (protocol v2): a belief per searcher and the target's, the truth, per
    # searcher a query, its answer, a report and its coverage into each neighbour's mailbox (at t = 0 the
    # server knows the positions exactly: 2 pairs of neighbours, later 3); plus the run's one stop message
    config = configfile.load(None, overrides=overrides("floor-10x10-m3", steps))
    plan = Plan(config)
    coverage = sum(len(plan.send_to(j, t)) for j in plan.ids for t in range(steps))
    assert coverage == 4 + 6 * (steps - 1)
    assert row["messages_per_step"] == pytest.approx(4 + 1 + 3 * 3 + (coverage + 1) / steps)
    side = ROWS["floor-10x10-m3"][1]
    assert row["bytes_per_step"] >= 8 * side * side  # the learned target's prior alone
    # every role's CPU holds the busy loops: 3 decisions, the server's model and trace times; and the
    # steps' CPU (start-up excluded) fits in the CPUs for the steps' wall time
    assert 3 * 0.5 + (2.0 - 1.5) + 0.25 <= row["cpu_ms_per_step"] <= row["ms_per_step"] * os.cpu_count()
    # a step's critical path holds the server's model time and one decision
    assert row["ms_per_step"] >= (2.0 - 1.5) + 0.5
    json.dumps(row)


def test_checked_floor_row_plays_the_floors_messages_and_validates_them():
    steps = 6
    work = {"model_ms_per_step": 1.0, "decision_ms_per_step": 0.6, "decision_ms_per_searcher": 0.2,
            "trace_ms_per_step": 0.1}
    floor = measure_row("floor-10x10-m3", quick=True, steps=steps, work=work)
    checked = measure_row("checked-10x10-m3", quick=True, steps=steps, work=work)
    assert (checked["name"], checked["mode"], checked["steps"], checked["processes"]) == ("checked-10x10-m3", "run",
                                                                                           steps, 5)
    assert checked["work"] == work
    for key in ("messages_per_step", "bytes_per_step", "received_per_searcher_per_step"):
        assert checked[key] == floor[key], key  # the same exchange: only the reading differs


def test_floor_row_measures_the_sim_row_itself_when_not_given_its_times():
    row = measure_row("floor-10x10-m3", quick=True, steps=3)
    assert set(row["work"]) == set(FLOOR_WORK)
    assert all(v > 0.0 for v in row["work"].values())
    assert row["work"]["decision_ms_per_step"] == pytest.approx(3 * row["work"]["decision_ms_per_searcher"])


def test_floor_row_after_the_sim_row_of_its_round_through_the_cli(tmp_path):
    out = tmp_path / "bench.json"
    # asked before the sim row, the floor still runs after it and spends that row's measured times
    proc = subprocess.run([sys.executable, "-m", "common.cli", "bench", "--only", "floor-10x10-m3", "--only",
                           "sim-10x10-m3", "--steps", "4", "--json", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    floor, sim = json.loads(out.read_text(encoding="utf-8"))  # in the order asked
    assert (sim["name"], floor["name"]) == ("sim-10x10-m3", "floor-10x10-m3")
    assert floor["work"] == {key: sim[key] for key in FLOOR_WORK}
    assert floor["overhead_vs_sim"] == pytest.approx(floor["ms_per_step"] / sim["ms_per_step"])
    assert f"protocol floor / mts sim (10x10 m=3): {floor['overhead_vs_sim']:.2f}" in proc.stdout

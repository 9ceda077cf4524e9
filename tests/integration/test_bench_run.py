"""``mts bench``'s run row for real: N + 2 processes, their summary and the searchers' stats read back.

No timing thresholds: the test checks what the row reports, not how fast it is.
"""

from __future__ import annotations

import json

import pytest

from common.commands import bench

pytestmark = pytest.mark.integration


def test_run_row_reports_decisions_and_traffic_over_processes():
    steps = 6
    row = bench.measure_row("run-10x10-m3", quick=True, steps=steps)
    assert (row["name"], row["mode"], row["steps"], row["processes"]) == ("run-10x10-m3", "run", steps, 5)
    for key in ("ms_per_step", "cpu_ms_per_step", "decision_ms_per_searcher", "decision_cpu_ms_per_searcher",
                "decision_ms_per_step"):
        assert isinstance(row[key], float) and row[key] > 0.0, key
    # the roles' CPU during the steps holds at least the searchers' deciding threads' CPU
    assert row["cpu_ms_per_step"] >= 3 * row["decision_cpu_ms_per_searcher"]
    # 3 searchers decide at every step but the first, in parallel processes
    assert row["decision_ms_per_step"] == pytest.approx(3 * row["decision_ms_per_searcher"])
    # per step at least: the broadcast, and per searcher a sense query, its answer and a report
    assert row["messages_per_step"] >= 1 + 3 * 3
    side = bench.ROWS["run-10x10-m3"][1]
    assert row["bytes_per_step"] >= 8 * side * side  # the broadcast's prior alone
    json.dumps(row)  # the --json output

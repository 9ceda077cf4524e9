"""Edge cases end to end through `Simulation`: every run finishes with valid, finite records."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from common.model.detection import detection
from common.model.sim import Simulation

CASES = {
    "no false alarms": ["searchers.pf=0.0"],
    "perfect detection": ["searchers.pd=1.0"],
    "perfect sensor": ["searchers.pd=1.0", "searchers.pf=0.0"],
    "belief all zero": ["initial_belief=0.0"],
    "belief all one": ["initial_belief=1.0"],
    "belief zeros and ones": ["grid=[2,3]", "initial_belief=[[0.0,1.0,0.0],[1.0,0.0,1.0]]"],
    "1 x 1 grid": ["grid=[1,1]", "searchers.count=1"],
    "1 x 1 grid, two searchers": ["grid=[1,1]", "searchers.count=2", 'searcher_policy="max_coverage"'],
    "1 x 1 grid, lookahead": ["grid=[1,1]", "searchers.count=1", 'searcher_policy="lookahead"'],
    "1 x 6 grid": ["grid=[1,6]", 'searcher_policy="max_coverage"', 'target_policy="max_distance"'],
    "r_s larger than the grid": ["grid=[3,4]", "sensing_radius=9"],
    "r_s larger than the grid, lookahead": ["grid=[3,3]", "sensing_radius=5", 'searcher_policy="lookahead"',
                                             "searchers.count=2", "max_steps=4"],
    "static target": ["target_mobility=0"],
    "static searchers": ["searcher_mobility=0", 'searcher_policy="lookahead"', "max_steps=4", "grid=[4,4]"],
    "fast target": ["target_mobility=2", 'target_policy="random"'],
    "perfect sensor, lookahead": ["grid=[4,4]", "searchers.pd=1.0", "searchers.pf=0.0",
                                  'searcher_policy="lookahead"', "max_steps=5"],
    "certain belief, lookahead": ["grid=[3,3]", "initial_belief=1.0", 'searcher_policy="lookahead"', "max_steps=5"],
    "one step": ["max_steps=1"],
    "negotiation rounds": ["negotiation_rounds=2", 'searcher_policy="lookahead"', "max_steps=4"],
    "Monte Carlo lookahead": ['searcher_policy="lookahead"', "lookahead.max_outcomes=1", "lookahead.mc_samples=4",
                              "max_steps=4"],
    "no inertia, full exploration": ['searcher_policy="lookahead"', "beta=0", "epsilon=1", "max_steps=4"],
    "heterogeneous with a perfect sensor": [
        "grid=[4,4]", "searchers.each=[{id=0,pd=1.0,pf=0.0},{id=4,pd=0.6,pf=0.3}]", 'searcher_policy="lookahead"',
        "max_steps=5",
    ],
}


def finite_probabilities(grid) -> bool:
    a = np.array(grid, dtype=np.float64)
    return bool(np.all(np.isfinite(a)) and np.all((a >= 0) & (a <= 1)))


@pytest.mark.parametrize("overrides", CASES.values(), ids=CASES.keys())
def test_edge_case_runs_cleanly(tiny_config, value_for, overrides):
    cfg = tiny_config("grid=[4,4]", "max_steps=10", *overrides, seed=1)
    records = list(Simulation(cfg, value_for(cfg)).records())
    json.dumps(records, allow_nan=False)  # what TraceWriter does: NaN or inf would raise
    *steps, end = records
    shape = tuple(cfg["grid"])
    assert end["type"] == "end" and end["steps"] == len(steps) >= 1
    for step in steps:
        assert finite_probabilities(step["prior"]) and finite_probabilities(step["posterior"])
        assert math.isfinite(step["entropy"]) and step["entropy"] >= 0
        assert 0 <= step["max_cell_entropy"] <= 1
        assert all(0 <= p < n for p, n in zip(step["target"], shape))
        for s in step["searchers"]:
            assert all(0 <= p < n for p, n in zip(s["pos"], shape))
        assert step["detected"] == detection(np.array(step["posterior"]), cfg["alpha"])[0]
    if end["detected_at"] is not None:
        assert isinstance(end["correct"], bool)


def test_1x1_grid_detects_the_only_cell(tiny_config, value_for):
    cfg = tiny_config("grid=[1,1]", "searchers.count=1", "max_steps=30", seed=0)
    *steps, end = Simulation(cfg, value_for(cfg)).records()
    assert end["detected_at"] is not None and end["correct"] is True
    assert steps[-1]["peak"] == [0, 0] == steps[-1]["target"]


def test_perfect_sensor_never_detects_a_wrong_cell(tiny_config, value_for):
    ends = []
    for seed in range(4):
        cfg = tiny_config("searchers.pd=1.0", "searchers.pf=0.0", "max_steps=40", seed=seed)
        *_, end = Simulation(cfg, value_for(cfg)).records()
        ends.append(end)
    detected = [e for e in ends if e["detected_at"] is not None]
    assert detected, "a perfect team should find the target on 5 x 5 within 40 steps"
    assert all(e["correct"] is True for e in detected)


def test_certain_empty_belief_is_never_detected(tiny_config, value_for):
    # Bayes cannot move a belief of exactly 0, and prediction only mixes zeros.
    cfg = tiny_config("initial_belief=0.0", "max_steps=8")
    *steps, end = Simulation(cfg, value_for(cfg)).records()
    assert end["detected_at"] is None and all(not np.any(np.array(s["posterior"])) for s in steps)


def test_learned_target_without_a_table_is_a_model_error(tiny_config):
    from common.errors import MtsError
    from common.model.agents import TargetModel

    cfg = tiny_config()
    rng = np.random.default_rng(0)
    with pytest.raises(MtsError, match="value table"):
        TargetModel(config=cfg, start_rng=rng, policy_rng=rng, value=None)


def test_a_session_close_that_times_out_is_logged_not_raised():
    """zenoh #2675: on a loaded machine ``close()`` can raise after the role's work is done."""
    import io
    import logging

    import zenoh

    from common.net.session import close_session
    from common.runtime import logs

    class Session:
        def close(self):
            raise zenoh.ZError("close operation timed out")

    stream = io.StringIO()
    logs.setup(label="searcher 3", stream=stream)  # as the role's process does (to its stderr)
    try:
        close_session(Session())
    finally:
        logging.getLogger(logs.ROOT).handlers.clear()
    assert stream.getvalue().strip() == "searcher 3: closing the zenoh session: close operation timed out"

"""One run that goes on, scored for many (detection_rule, alpha) readings, says what separate runs would."""

from __future__ import annotations

import pytest

from common.errors import ModelError
from common.model.config import resolve
from common.model.readings import ReadingScorer
from common.model.sim import Simulation

BASE = ("grid=[5,5]", "max_steps=150", 'searcher_policy="greedy"', "training.episodes=1", "training.steps=2",
        "training.belief_points=5", "searchers.pf=0.2")
READINGS = [(rule, alpha) for rule in ("max_cell", "total", "non_peak") for alpha in (0.3, 0.5, 0.9)]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_scoring_one_run_equals_separate_runs(seed, value_for):
    config = resolve(overrides=list(BASE), seed=seed)
    value = value_for(config)
    scorer = ReadingScorer(READINGS)
    own = None
    for record in Simulation(config, value).records(until=lambda r: scorer.done):
        if record["type"] == "step":
            scorer.add(record)
        else:
            own = record
    scored = {(r["detection_rule"], r["alpha"]): (r["detected_at"], r["correct"]) for r in scorer.results()}
    for rule, alpha in READINGS:
        separate = resolve(overrides=[*BASE, f'detection_rule="{rule}"', f"alpha={alpha}"], seed=seed)
        *_, end = Simulation(separate, value).records()
        assert scored[(rule, alpha)] == (end["detected_at"], end["correct"]), (rule, alpha)
    # the run's own reading (max_cell, 0.4) is its end record's, as if it had stopped there
    *_, stopped = Simulation(config, value).records()
    assert (own["detected_at"], own["correct"]) == (stopped["detected_at"], stopped["correct"])
    assert any(d is not None for d, _ in scored.values())  # the seeds detect under some reading


def test_a_run_that_goes_on_has_the_same_steps_before_its_detection(value_for):
    config = resolve(overrides=list(BASE), seed=1)
    stopped = [r for r in Simulation(config, value_for(config)).records() if r["type"] == "step"]
    going_on = [r for r in Simulation(config, value_for(config)).records(until=lambda r: False) if r["type"] == "step"]
    assert stopped[-1]["detected"] and len(going_on) == config["max_steps"] > len(stopped)
    assert going_on[:len(stopped)] == stopped


def test_bad_readings_and_records_out_of_order_are_refused():
    with pytest.raises(ModelError, match="a reading is a rule of"):
        ReadingScorer([("sum", 0.4)])
    with pytest.raises(ModelError, match="a reading is a rule of"):
        ReadingScorer([("total", 1.0)])
    scorer = ReadingScorer([("total", 0.4)])
    with pytest.raises(ModelError, match="in order"):
        scorer.add({"t": 3, "posterior": [[0.5]], "target": [0, 0]})

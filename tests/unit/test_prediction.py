"""What the server predicts the target with (config key ``prediction``), and the detection rule it applies."""

from __future__ import annotations

import numpy as np
import pytest

from common.contract.trace import read_trace
from common.errors import ConfigError
from common.model.agents import ServerModel
from common.model.belief import transition
from common.model.config import resolve
from common.model.sim import Simulation
from common.model.strategies import strategy_family

BASE = ("grid=[5,5]", "max_steps=30", 'searcher_policy="greedy"', "training.episodes=1", "training.steps=2",
        "training.belief_points=5")


def _steps(config, value):
    return list(Simulation(config, value).records())


@pytest.mark.parametrize("name", ["uniform", "lazy0.5", "driftE0.8"])
def test_a_named_strategy_predicts_every_step(name, value_for):
    config = resolve(overrides=[*BASE, f'prediction="{name}"'], seed=2)
    records = [r for r in _steps(config, value_for(config)) if r["type"] == "step"]
    names, pis = strategy_family(1)
    pi = pis[names.index(name)]
    assert {r["pi_name"] for r in records} == {name}
    for before, after in zip(records, records[1:]):
        assert np.array_equal(np.array(before["pi_next"]), pi)
        assert np.array_equal(np.array(after["prior"]), transition(np.array(before["posterior"]), pi))


def test_truth_is_the_random_targets_uniform_walk(value_for):
    config = resolve(overrides=[*BASE, 'target_policy="random"', 'prediction="truth"'], seed=2)
    uniform = resolve(overrides=[*BASE, 'target_policy="random"', 'prediction="uniform"'], seed=2)
    steps = [r for r in _steps(config, value_for(config)) if r["type"] == "step"]
    same = [r for r in _steps(uniform, value_for(uniform)) if r["type"] == "step"]
    assert [r["posterior"] for r in steps] == [r["posterior"] for r in same]
    assert {r["pi_name"] for r in steps} == {"uniform"}


def test_learned_is_algorithm_1s_choice(value_for):
    config = resolve(overrides=list(BASE), seed=2)
    value = value_for(config)
    server = ServerModel(config=config, value=value)
    post = np.full((5, 5), 0.04)
    post[1, 3] = 0.7
    name, pi = server.predict_with(post)
    k = value.choose(post)
    assert name == value.names[k] and np.array_equal(pi, value.pis[k])


def test_the_detection_rule_changes_when_a_run_stops(value_for):
    """The same run (same seed: the same evidence up to the first stop) stops no later under non_peak than under
    max_cell, and no earlier under total: total implies max_cell implies non_peak, step by step."""
    ends = {}
    for rule in ("non_peak", "max_cell", "total"):
        config = resolve(overrides=[*BASE, f'detection_rule="{rule}"', "max_steps=120"], seed=5)
        *_, end = _steps(config, value_for(config))
        ends[rule] = end["steps"]
    assert ends["non_peak"] <= ends["max_cell"] <= ends["total"]


@pytest.mark.parametrize(("assignment", "match"), [
    ('detection_rule="sum"', r"detection_rule = 'sum': must be one of max_cell, total, non_peak"),
    ('prediction="psychic"', r"prediction = 'psychic': must be learned, truth, or a strategy of the family"),
    ('prediction="truth"', r"prediction = 'truth': the target's own strategy is defined only for target_policy "
                           r"random"),
    ("prediction=3", r"prediction = 3"),
])
def test_bad_readings_are_refused_in_one_line(assignment, match):
    with pytest.raises(ConfigError, match=match):
        resolve(overrides=[*BASE, assignment])


def test_the_readings_are_in_the_trace_header(cli, tmp_path):
    sets = [x for kv in (*BASE, 'detection_rule="total"', 'prediction="lazy0.25"') for x in ("--set", kv)]
    code, _, err = cli("sim", "--out", str(tmp_path / "run"), "--no-record", "--quiet", *sets)
    assert code == 0, err
    header, steps, _ = read_trace(tmp_path / "run" / "trace.jsonl")
    assert header["config"]["detection_rule"] == "total" and header["config"]["prediction"] == "lazy0.25"
    assert {s["pi_name"] for s in steps} == {"lazy0.25"}

"""Determinism (docs/contracts.md, "Determinism": a contract): the RNG stream layout, and same seed ->
byte-identical trace steps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from common.contract.trace import step_lines
from common.model.rng import get_state, set_state, streams
from common.model.sim import Simulation

SIM_ARGS = ["--set", "grid=[5,5]", "--set", "max_steps=20", "--set", 'searcher_policy="greedy"',
            "--set", "training.episodes=1", "--set", "training.steps=2", "--set", "training.belief_points=5",
            "--quiet"]


def test_stream_spawn_order():
    # Spawn order: target start, target policy, then per sorted searcher id: policy, sensor.
    s = streams(42, [9, 2, 5])
    children = np.random.SeedSequence(42).spawn(8)
    expected = [np.random.default_rng(c).random(4) for c in children]
    got = [s.target_start, s.target_policy]
    for sid in (2, 5, 9):
        got += [s.searcher_policy[sid], s.searcher_sensor[sid]]
    for gen, want in zip(got, expected):
        np.testing.assert_array_equal(gen.random(4), want)
    assert sorted(s.searcher_policy) == [2, 5, 9] == sorted(s.searcher_sensor)


def test_streams_are_independent_objects_and_restorable():
    s = streams(1, [0, 1])
    gens = [s.target_start, s.target_policy, *s.searcher_policy.values(), *s.searcher_sensor.values()]
    assert len({id(g) for g in gens}) == 6
    state = json.loads(json.dumps(get_state(s.searcher_sensor[1])))  # JSON-able for checkpoints
    first = s.searcher_sensor[1].random(5)
    set_state(s.searcher_sensor[1], state)
    np.testing.assert_array_equal(s.searcher_sensor[1].random(5), first)


def test_simulation_uses_the_stream_layout(tiny_config, value_for):
    cfg = tiny_config('target_policy="random"', "searchers.count=2", seed=11)
    sim = Simulation(cfg, value_for(cfg))
    start = np.random.default_rng(np.random.SeedSequence(11).spawn(6)[0])
    assert sim.target.position == tuple(int(x) for x in divmod(int(start.integers(25)), 5))


def test_in_process_runs_are_identical(tiny_config, value_for):
    cfg = tiny_config("searchers.count=2", seed=5)
    a = list(Simulation(cfg, value_for(cfg)).records())
    b = list(Simulation(cfg, value_for(cfg)).records())
    assert [json.dumps(r) for r in a] == [json.dumps(r) for r in b]


@pytest.mark.integration
def test_mts_sim_twice_gives_byte_identical_steps(mts_process, tmp_path):
    runs = {}
    for name, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        proc = mts_process("sim", *SIM_ARGS, "--seed", seed, "--out", str(tmp_path / name))
        assert proc.returncode == 0, proc.stderr
        runs[name] = step_lines(tmp_path / name / "trace.jsonl")
    assert runs["a"] and runs["a"] == runs["b"]
    assert runs["a"] != runs["c"]

"""The PettingZoo env (mts.env, docs/policies.md): PettingZoo's own API and seed tests, spaces, reward, end."""

from __future__ import annotations

import numpy as np
import plugin_policies
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test  # the extra mts[env], in the test extra

from common.model.config import resolve
from common.model.sim import Simulation
from common.runtime.tables import target_value
from mts.env import parallel_env

SMALL = {"grid": [6, 6], "max_steps": 30, "searchers": {"count": 2, "pd": 0.8, "pf": 0.1},
         "training": {"episodes": 1, "steps": 2, "belief_points": 5}}


def test_pettingzoo_api_test():
    parallel_api_test(parallel_env(config=SMALL), num_cycles=40)


def test_pettingzoo_seed_test():
    parallel_seed_test(lambda: parallel_env(config=SMALL, reveal_target=True), num_cycles=40)


def test_the_spaces_and_the_first_observation():
    env = parallel_env(config=SMALL)
    observations, infos = env.reset(seed=3)
    assert env.agents == ["searcher_0", "searcher_1"] and set(infos["searcher_0"]) == {"t", "detected"}
    for agent in env.agents:
        assert env.observation_space(agent).contains(observations[agent])
        assert env.action_space(agent).n == 9
    obs = observations["searcher_0"]
    r, c = obs["position"]
    assert (r, c) == (0, 1) and obs["belief"].shape == (9, 9)  # the lookahead's belief radius 4
    assert obs["belief"][4, 4] == env.sim.server.prior[0, 1] and obs["belief"][0, 0] == 0.0  # off the grid
    assert obs["action_mask"].tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 1]  # the first row: nothing upward
    assert obs["coverage"][4, 6] == 1  # searcher 1 at (0, 4) covers (0, 3), two cells to the right


def test_the_env_plays_the_sim_with_the_same_moves():
    """Actions that make the moves a sim run made give that run's records, and the documented reward."""
    config = {**SMALL, "searcher_policy": "greedy", "seed": 4, "alpha": 1e-6, "max_steps": 12}
    env = parallel_env(config=config, reveal_target=True)
    resolved = resolve(config)
    records = [r for r in Simulation(resolved, target_value(resolved, quiet=True)).records() if r["type"] == "step"]
    env.reset(seed=4)
    for t in range(1, len(records)):
        actions = {a: env.action_of(a, tuple(records[t]["searchers"][k]["pos"])) for k, a in enumerate(env.agents)}
        _, rewards, terminations, truncations, infos = env.step(actions)
        assert env.record == records[t]
        assert rewards["searcher_0"] == pytest.approx(records[t - 1]["entropy"] - records[t]["entropy"])
        assert infos["searcher_1"]["target"] == tuple(records[t]["target"])
    assert truncations["searcher_0"] and not terminations["searcher_0"] and env.agents == []


def test_a_plugin_policy_steps_the_env_as_it_runs_in_the_sim():
    """The env's view is the protocol's: a plug-in stepping the env through it makes the sim run's moves."""
    config = resolve({**SMALL, "searcher_policy": "plugin_policies:Uphill", "seed": 2, "alpha": 1e-6,
                      "max_steps": 10, "searchers": {"count": 3, "pd": 0.8, "pf": 0.1}})
    records = [r for r in Simulation(config, target_value(config, quiet=True)).records() if r["type"] == "step"]
    env = parallel_env(config=config)
    env.reset(seed=2)
    policies = {a: plugin_policies.Uphill(config=config, searcher_id=k) for k, a in enumerate(env.agents)}
    rng = np.random.default_rng(0)
    view = env.view("searcher_0")
    assert view.prior.shape == (5, 6) and view.origin == (0, 0)  # belief radius 4 from (0, 1), clipped
    for t in range(1, len(records)):
        env.step({a: env.action_of(a, policy.decide(env.view(a), rng)) for a, policy in policies.items()})
        assert env.record == records[t]


def test_detection_terminates_and_rgb_array_renders():
    env = parallel_env(config={**SMALL, "grid": [3, 3], "searchers": {"count": 1, "pd": 1.0, "pf": 0.0},
                               "sensing_radius": 1, "max_steps": 50}, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (255, 255, 3) and len(np.unique(frame.reshape(-1, 3), axis=0)) > 2
    ended = None
    while env.agents:
        _, _, terminations, truncations, infos = env.step({"searcher_0": 4})
        ended = terminations["searcher_0"], infos["searcher_0"]["detected"]
    assert ended == (True, True)  # a perfect sensor over the whole 3x3 grid detects

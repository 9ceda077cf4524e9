"""Phase 1: value iteration (eq_target_bellman) and the learned table's determinism, storage and use."""

from __future__ import annotations

import numpy as np
import pytest

from common.model.belief import kl_bernoulli, transition
from common.model.target_learning import TargetValue, train_target_value, training_hash, value_iteration
from common.runtime.tables import load_table, save_table

GRID = np.array([0.0, 0.5, 1.0])
# Two strategies. next_mean[j, k] is the next average belief from grid[j] under strategy k.
REWARD = np.array([[1.0, 0.0], [0.0, 2.0], [-1.0, -2.5]])
NEXT = np.array([[0.0, 1.0], [0.25, 0.5], [1.0, 0.0]])
XI = 0.5
# By hand: V(0) = 1 + V(0)/2 = 2 (strategy 0; strategy 1 gives V(1)/2 < 2);
# V(0.5) = 2 + V(0.5)/2 = 4 (strategy 1; strategy 0 gives (V(0) + V(0.5))/4 = 1.5);
# V(1) = max(-1 + V(1)/2, -2.5 + V(0)/2) = max(-1.75, -1.5) = -1.5.
FIXED_POINT = np.array([2.0, 4.0, -1.5])


def bellman(value, grid, reward, next_mean, xi):
    return np.max(reward + xi * np.interp(next_mean, grid, value), axis=1)


def test_value_iteration_reaches_the_hand_computed_fixed_point():
    value, iterations = value_iteration(GRID, REWARD, NEXT, xi=XI, tolerance=1e-12, max_iterations=10_000)
    np.testing.assert_allclose(value, FIXED_POINT, atol=1e-11)
    assert iterations < 10_000
    # At the result the Bellman equation holds to within xi * tolerance.
    assert np.max(np.abs(bellman(value, GRID, REWARD, NEXT, XI) - value)) <= XI * 1e-12 + 1e-15


def test_value_iteration_is_a_sup_norm_contraction():
    # tolerance 0 never stops early, so max_iterations = n gives the n-th iterate from V = 0.
    iterates = [np.zeros(3)] + [
        value_iteration(GRID, REWARD, NEXT, xi=XI, tolerance=0.0, max_iterations=n)[0] for n in range(1, 30)
    ]
    changes = [np.max(np.abs(b - a)) for a, b in zip(iterates, iterates[1:])]
    for before, after in zip(changes, changes[1:]):
        assert after <= XI * before + 1e-15
    for n, v in enumerate(iterates):
        assert np.max(np.abs(v - FIXED_POINT)) <= XI**n * np.max(np.abs(FIXED_POINT)) + 1e-15
    assert value_iteration(GRID, REWARD, NEXT, xi=XI, tolerance=0.0, max_iterations=7)[1] == 7


def test_value_iteration_without_discount_is_the_best_immediate_reward():
    value, iterations = value_iteration(GRID, REWARD, NEXT, xi=0.0, tolerance=1e-12, max_iterations=100)
    np.testing.assert_array_equal(value, REWARD.max(axis=1))
    assert iterations == 2  # one step to reach max R, one to see no change


# ---------------------------------------------------------------- train_target_value

@pytest.fixture
def tiny(tiny_config):
    return tiny_config("grid=[3,3]", "searchers.count=2", "training.episodes=2", "training.steps=3")


def fields(value: TargetValue):
    return {
        "grid": value.grid, "value": value.value, "next_mean": value.next_mean, "reward": value.reward,
        "samples": value.samples, "pis": value.pis,
    }


def test_training_is_deterministic(tiny):
    a, b = train_target_value(tiny), train_target_value(tiny)
    for key, array in fields(a).items():
        np.testing.assert_array_equal(array, fields(b)[key], err_msg=key)
    assert a.names == b.names and a.iterations == b.iterations and a.config_hash == b.config_hash


def test_training_seed_matters(tiny, tiny_config):
    other = tiny_config("grid=[3,3]", "searchers.count=2", "training.episodes=2", "training.steps=3", "training.seed=1")
    a, b = train_target_value(tiny), train_target_value(other)
    assert a.config_hash != b.config_hash
    assert not np.array_equal(a.next_mean, b.next_mean)


def test_learned_table_is_consistent(tiny):
    value = train_target_value(tiny)
    k = len(value.names)
    assert k == 21 and value.pis.shape == (k, 3, 3)
    assert value.grid.shape == (5,) and value.next_mean.shape == (5, k) and value.reward.shape == (5, k)
    assert np.all(value.reward <= 1e-12), "the reward is minus a sum of KL divergences"
    assert np.all((value.next_mean >= 0) & (value.next_mean <= 1))
    assert value.samples.sum() == 2 * 3 * k  # episodes * steps samples for each strategy
    assert value.iterations < tiny["training"]["max_iterations"]
    residual = bellman(value.value, value.grid, value.reward, value.next_mean, value.xi) - value.value
    assert np.max(np.abs(residual)) <= value.xi * tiny["training"]["tolerance"] + 1e-12


def test_save_and_load_round_trip(tiny, tmp_path):
    value = train_target_value(tiny)
    path = tmp_path / "table.npz"
    save_table(value, path)
    loaded = load_table(path)
    for key, array in fields(value).items():
        np.testing.assert_array_equal(array, fields(loaded)[key], err_msg=key)
        assert fields(loaded)[key].dtype == array.dtype
    assert loaded.names == value.names and isinstance(loaded.names[0], str)
    assert loaded.xi == value.xi and loaded.iterations == value.iterations
    assert loaded.config_hash == value.config_hash == training_hash(tiny)
    belief = np.random.default_rng(0).random((3, 3))
    np.testing.assert_array_equal(loaded.scores(belief), value.scores(belief))


def test_choose_is_the_argmax_of_scores(tiny):
    value = train_target_value(tiny)
    rng = np.random.default_rng(1)
    beliefs = [np.full((3, 3), 0.5), np.zeros((3, 3)), *[rng.random((3, 3)) * s for s in (0.1, 0.5, 1.0)]]
    for belief in beliefs:
        scores = value.scores(belief)
        assert scores.shape == (21,) and np.all(np.isfinite(scores))
        assert value.choose(belief) == int(np.argmax(scores))
    # Algorithm 1: score(pi) = -sum_a KL(T(b, pi)_a || mean b) + xi V~(b-hat(mean b, pi)).
    belief = beliefs[-1]
    mean = float(belief.mean())
    for k, pi in enumerate(value.pis):
        immediate = -float(kl_bernoulli(transition(belief, pi), mean).sum())
        next_mean = np.interp(mean, value.grid, value.next_mean[:, k])
        future = float(np.interp(next_mean, value.grid, value.value))
        assert value.scores(belief)[k] == pytest.approx(immediate + value.xi * future, rel=1e-12, abs=1e-12)


def test_training_hash_depends_only_on_phase_1_keys(tiny_config):
    base = training_hash(tiny_config())
    for same in ("seed=9", "max_steps=7", "alpha=0.2", 'target_policy="random"', 'searcher_policy="max_coverage"',
                 "initial_belief=0.3", "lookahead.mc_samples=3", "network.deadline_ms=10"):
        assert training_hash(tiny_config(same)) == base, same
    for different in ("grid=[4,5]", "sensing_radius=2", "searchers.pf=0.2", "searchers.count=2", "xi=0.3",
                      "beta=0.1", "training.seed=3", "target_mobility=2"):
        assert training_hash(tiny_config(different)) != base, different

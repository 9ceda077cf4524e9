"""Step the PettingZoo env with the example's policy (docs/policies.md, "The env").

    python examples/sweep/play_env.py [SEED]

Each searcher decides with mts_sweep's Sweep on the protocol's view the env gives it (env.view), and the
env turns the chosen cell into the agent's action (env.action_of). It prints the shared reward (bits of
entropy gone) and how the episode ended, and saves the last frame as sweep-env.png if matplotlib is there.
"""

from __future__ import annotations

import sys

import numpy as np
from mts_sweep import Sweep

from mts.env import parallel_env


def main(seed: int = 0) -> None:
    env = parallel_env(config={"grid": [10, 10], "searcher_policy": "mts_sweep:Sweep"}, render_mode="rgb_array")
    observations, infos = env.reset(seed=seed)
    policies = {agent: Sweep(config=env.config, searcher_id=k) for k, agent in enumerate(env.agents)}
    rng = np.random.default_rng(seed)
    total, t = 0.0, 0
    while env.agents:
        actions = {agent: env.action_of(agent, policy.decide(env.view(agent), rng)) for agent, policy in policies.items()}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        total += rewards["searcher_0"]
        t = infos["searcher_0"]["t"]
    how = "detected" if terminations["searcher_0"] else "truncated"
    print(f"seed {seed}: {how} at step {t}; entropy gone: {total:.1f} bits")
    try:
        import matplotlib.pyplot as plt
    except ImportError:
        return
    plt.imsave("sweep-env.png", env.render())


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 0)

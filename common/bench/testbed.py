"""The testbed's bench rows (docs/policies.md): the PettingZoo env's step and the policy protocol's cost.

- ``env-RxC-mM``: the env (:mod:`mts.env`) on the grid and team of ``sim-RxC-mM``, stepped with uniformly
  random feasible actions (drawn outside the timed ``env.step``): ``ms_per_step`` is the time of ``env.step``
  (the model's step and the observations), against the sim row's (whose steps include the paper's decisions
  and the trace) and against the sim row's without its decisions.
- ``protocol-10x10-m3``: what the policy protocol adds per decision: a trivial plug-in (:class:`TrivialPolicy`,
  it stays) decided through :class:`common.model.agents.SearcherModel` (``begin_step``, ``propose``,
  ``commit``) against its ``decide`` called alone.
"""

from __future__ import annotations

import resource
import time

import numpy as np

from common.bench.rows import overrides
from common.contract import configfile


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _config(name: str, steps: int, *extra: str) -> dict:
    return configfile.load(None, overrides=[*overrides(name, steps), *extra])


def measure_env(name: str, steps: int) -> dict:
    from common.runtime.warmup import warm_up
    from mts.env import parallel_env

    env = parallel_env(config=_config(name, steps))
    warm_up()
    observations, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    wall = cpu = 0.0
    done = 0
    while env.agents:
        actions = {a: int(rng.choice(np.flatnonzero(observations[a]["action_mask"]))) for a in env.agents}
        wall0, cpu0 = time.perf_counter(), time.process_time()
        observations, *_ = env.step(actions)
        wall, cpu = wall + time.perf_counter() - wall0, cpu + time.process_time() - cpu0
        done += 1
    return {"ms_per_step": 1e3 * wall / done, "cpu_ms_per_step": 1e3 * cpu / done, "steps": done,
            "peak_rss_mb": _peak_rss_mb()}


class TrivialPolicy:
    """The ``protocol-10x10-m3`` row's plug-in: it stays (the protocol's cost, and nothing else)."""

    def __init__(self, *, config: dict, searcher_id: int):
        pass

    def decide(self, view, rng):
        return view.position


def measure_protocol(name: str, decisions: int) -> dict:
    from common.model.agents import SearcherModel
    from common.model.protocol import SearcherView

    config = _config(name, 10, f'searcher_policy="{__name__}:TrivialPolicy"')
    model = SearcherModel(config=config, searcher_id=1, policy_rng=np.random.default_rng(0),
                          sensor_rng=np.random.default_rng(1))
    prior, pi = np.full((9, 9), 0.5), np.full((3, 3), 1 / 9)
    others = {0: (0, 1), 2: (0, 8)}
    origin = (0, 1)
    view = SearcherView(model.position, ((0, 4), (0, 5), (0, 6), (1, 4), (1, 5), (1, 6)), prior, origin, pi, others)
    policy, rng = model.impl, model.policy_rng
    wall0 = time.perf_counter()
    for _ in range(decisions):
        model.begin_step(prior=prior, pi=pi, others_prev=others, origin=origin)
        model.commit(model.propose(others))
    through = time.perf_counter() - wall0
    wall0 = time.perf_counter()
    for _ in range(decisions):
        policy.decide(view, rng)
    alone = time.perf_counter() - wall0
    return {"ms_per_step": 1e3 * through / decisions, "cpu_ms_per_step": 1e3 * through / decisions,
            "decide_alone_ms": 1e3 * alone / decisions, "protocol_ms_per_decision": 1e3 * (through - alone) / decisions,
            "steps": decisions, "peak_rss_mb": _peak_rss_mb()}

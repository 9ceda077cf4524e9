"""The search as a PettingZoo ``ParallelEnv`` over the in-process model (docs/policies.md, "The env").

    from mts.env import parallel_env
    env = parallel_env(config={"grid": [10, 10]}, render_mode="rgb_array")
    observations, infos = env.reset(seed=0)
    while env.agents:
        actions = {agent: env.action_space(agent).sample(mask=observations[agent]["action_mask"])
                   for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)

The agents are the searchers (``searcher_<id>``); the target, the server's fusion, detection and prediction
are the model of ``mts sim`` (:class:`common.model.sim.Simulation`), stepped in this process. An action is
the index of a displacement in the fixed move order (:func:`common.model.geometry.displacements`); one that
leaves the grid keeps the searcher where it is (the observation's ``action_mask`` marks the feasible ones).
An observation is what the policy protocol gives a searcher (:class:`common.model.protocol.SearcherView`),
as fixed-shape arrays; :meth:`SearchEnv.view` gives the view itself, for a plug-in policy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:  # an optional extra
    raise ImportError(f"mts.env needs PettingZoo and Gymnasium: pip install 'mts[env]' ({exc})") from None

from common.contract import configfile
from common.model.config import resolve
from common.model.geometry import Position, displacements, feasible_moves, window
from common.model.neighbours import neighbour_sets, radii_of
from common.model.protocol import SearcherView
from common.model.sim import Simulation
from common.runtime.tables import target_value


class _Commanded:
    """The searcher policy of an env agent: the move its last action chose (or stay, if it leaves the grid)."""

    def __init__(self, displacement: list[Position]):
        self.displacement = displacement
        self.action = 0

    def decide(self, view: SearcherView, rng: np.random.Generator) -> Position:
        dr, dc = self.displacement[self.action]
        move = (view.position[0] + dr, view.position[1] + dc)
        return move if move in view.moves else view.position


def parallel_env(config: dict | str | Path | None = None, *, render_mode: str | None = None,
                 reveal_target: bool = False) -> SearchEnv:
    """The env of ``config``: a config dict (the keys of docs/contracts.md, "Config"; a trace header's
    config too), a run config file, or None (the defaults: E1). ``reveal_target``: ``infos`` also carry the
    target's true cell."""
    return SearchEnv(config, render_mode=render_mode, reveal_target=reveal_target)


class SearchEnv(ParallelEnv):
    """See the module docstring. Spaces, per agent (``w = 2 B + 1``, ``B`` the belief radius of the config's
    ``searcher_policy``; ``n = (2 r_ms + 1)^2``):

    - ``position``: ``Box(0, [rows - 1, cols - 1], (2,), int64)``, its cell;
    - ``belief``: ``Box(0, 1, (w, w), float64)``, the prior ``b(t)`` around it, centred, 0 off the grid;
    - ``coverage``: ``Box(0, m - 1, (w, w), int64)``, how many neighbours (searchers within the decision
      radius) cover each cell of that window with their last coverage;
    - ``action_mask``: ``Box(0, 1, (n,), int8)``, 1 for the actions that stay on the grid.

    Reward: the drop in the posterior's total entropy (bits) over the step, shared by all searchers.
    ``terminations``: all True at the alpha detection; ``truncations``: all True after ``max_steps`` steps.
    ``infos[agent]``: ``t``, ``detected``, and ``target`` (its true cell) only with ``reveal_target``.
    """

    metadata = {"name": "mts_search_v0", "render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, config: dict | str | Path | None = None, *, render_mode: str | None = None,
                 reveal_target: bool = False):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: must be None or rgb_array")
        if isinstance(config, (str, Path)):
            self.config = configfile.load(config)
        else:
            self.config = resolve(config or {})
        self.render_mode, self.reveal_target = render_mode, reveal_target
        cfg = self.config
        self.ids = [s["id"] for s in cfg["searchers"]]
        self.possible_agents = [f"searcher_{i}" for i in self.ids]
        self.agents: list[str] = []
        self._id = dict(zip(self.possible_agents, self.ids))
        self.shape = tuple(cfg["grid"])
        self.displacement = list(displacements(cfg["searcher_mobility"]))
        self._radii = radii_of(cfg)  # (decision, belief): those of the config's searcher_policy
        self.width = 2 * self._radii[1] + 1
        rows, cols = self.shape
        w, n, m = self.width, len(self.displacement), len(self.ids)
        obs = spaces.Dict({
            "position": spaces.Box(low=0, high=np.array([rows - 1, cols - 1]), shape=(2,), dtype=np.int64),
            "belief": spaces.Box(low=0.0, high=1.0, shape=(w, w), dtype=np.float64),
            "coverage": spaces.Box(low=0, high=max(m - 1, 1), shape=(w, w), dtype=np.int64),
            "action_mask": spaces.Box(low=0, high=1, shape=(n,), dtype=np.int8),
        })
        act = spaces.Discrete(n)
        self._observation_spaces = {a: obs for a in self.possible_agents}
        self._action_spaces = {a: act for a in self.possible_agents}
        self._seed = cfg["seed"]
        self.sim: Simulation | None = None
        self._value = None
        self._obs: dict[str, dict] = {}

    def observation_space(self, agent: str) -> spaces.Space:  # one object per agent, as PettingZoo asks
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    # ------------------------------------------------------------------ the episode
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed = int(seed)
        config = {**self.config, "seed": self._seed}
        self._seed += 1  # the next reset without a seed plays the next seed
        if self._value is None:
            self._value = target_value(config, quiet=True)  # Phase 1 does not depend on the seed
        self.sim = Simulation(config, self._value)
        self._commands = {}
        for sid, searcher in self.sim.searchers.items():
            searcher.use(command := _Commanded(self.displacement))
            self._commands[sid] = command
        self.t = 0
        self.record = self.sim.sense_and_fuse(0)
        self.agents = list(self.possible_agents)
        self._observe()
        return dict(self._obs), self._infos()

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        for agent, action in actions.items():
            self._commands[self._id[agent]].action = int(action)
        before = self.record["entropy"]
        self.t += 1
        self.sim.move(self.t)
        self.record = self.sim.sense_and_fuse(self.t)
        reward = before - self.record["entropy"]
        done = bool(self.record["detected"])
        cut = not done and self.t + 1 >= self.config["max_steps"]
        agents = self.agents
        self._observe()
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, done)
        truncations = dict.fromkeys(agents, cut)
        infos = self._infos()
        if done or cut:
            self.agents = []
        return dict(self._obs), rewards, terminations, truncations, infos

    def _infos(self) -> dict:
        info = {"t": self.t, "detected": bool(self.record["detected"])}
        if self.reveal_target:
            info["target"] = tuple(self.record["target"])
        return {agent: dict(info) for agent in self.agents}

    def _peers(self) -> tuple[dict[int, Position], dict[int, tuple[int, ...]]]:
        positions = {sid: s.position for sid, s in self.sim.searchers.items()}
        peers = neighbour_sets({sid: (self.t, p) for sid, p in positions.items()}, horizon=self.t,
                               radius=self._radii[0], mobility=self.config["searcher_mobility"])
        return positions, peers

    def _observe(self) -> None:
        """Every agent's observation of ``b(t + 1)``, the next decision's view, as arrays (cached until the next step)."""
        b, w = self._radii[1], self.width
        padded = np.pad(self.sim.server.prior, b)
        rs = self.config["sensing_radius"]
        positions, peers = self._peers()
        rows, cols = self.shape
        self._obs = {}
        for agent in self.agents:
            sid = self._id[agent]
            r, c = positions[sid]
            coverage = np.zeros((w, w), dtype=np.int64)
            for j in peers[sid]:
                qr, qc = positions[j][0] - r + b, positions[j][1] - c + b
                coverage[max(qr - rs, 0): max(qr + rs + 1, 0), max(qc - rs, 0): max(qc + rs + 1, 0)] += 1
            mask = np.array([0 <= r + dr < rows and 0 <= c + dc < cols for dr, dc in self.displacement], dtype=np.int8)
            self._obs[agent] = {"position": np.array([r, c], dtype=np.int64),
                                "belief": padded[r: r + w, c: c + w].copy(), "coverage": coverage,
                                "action_mask": mask}

    # ------------------------------------------------------------------ for plug-in policies
    def view(self, agent: str) -> SearcherView:
        """The protocol's view of ``agent`` for its next decision, as ``mts sim`` would give it."""
        sid = self._id[agent]
        positions, peers = self._peers()
        position = positions[sid]
        rows, cols = window(position, self._radii[1], self.shape)
        prior = self.sim.server.prior[rows, cols]
        prior.flags.writeable = False
        moves = feasible_moves(position, self.config["searcher_mobility"], self.shape)
        return SearcherView(position, moves, prior, (rows.start, cols.start), self.sim.server.pi,
                            {j: positions[j] for j in peers[sid]})

    def action_of(self, agent: str, move: Position) -> int:
        """The action that moves ``agent`` to the cell ``move`` (one of its view's moves)."""
        r, c = self.sim.searchers[self._id[agent]].position
        return self.displacement.index((move[0] - r, move[1] - c))

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """``rgb_array``: the prior as grey (white = 1), the searchers' coverage tinted blue, the searchers
        blue, the target red; ``uint8`` of shape ``(rows * s, cols * s, 3)``, ``s`` pixels a cell."""
        if self.render_mode is None or self.sim is None:
            return None
        rows, cols = self.shape
        grey = (255 * self.sim.server.prior).astype(np.uint8)
        frame = np.repeat(grey[:, :, None], 3, axis=2)
        rs = self.config["sensing_radius"]
        for s in self.sim.searchers.values():
            area = frame[window(s.position, rs, self.shape)]
            area[..., 2] = np.maximum(area[..., 2], 160)
        for s in self.sim.searchers.values():
            frame[s.position] = (30, 60, 220)
        frame[self.sim.target.position] = (220, 30, 30)
        scale = max(1, 256 // max(rows, cols))
        return np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1)

    def close(self) -> None:
        self.sim = None


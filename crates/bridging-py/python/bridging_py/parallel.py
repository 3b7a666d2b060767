"""One bridging episode as a PettingZoo ``ParallelEnv``.

Each agent observes its one-hop neighborhood: ``features`` float32 ``[K, 9]`` (raw node
features of itself, then its neighbors ascending, zero padded) and ``mask`` int8 ``[K]``.
Every agent receives the shared team reward. Episodes end by truncation after
``episode_steps`` decisions (100 in the paper's setup).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ._core import NODE_FEATURES
from .vector import VecEnv


class BridgingParallelEnv(ParallelEnv):
    metadata = {"name": "bridging_v0", "render_modes": []}

    def __init__(self, n_agents: int = 3, neighborhood_size: Optional[int] = None, config: Optional[dict] = None):
        self._vec = VecEnv(1, n_agents=n_agents, neighborhood_size=neighborhood_size, config=config)
        self.possible_agents = [f"agent_{i}" for i in range(self._vec.n_agents)]
        self.agents = []
        k = self._vec.neighborhood_size
        self._obs_space = spaces.Dict({
            "features": spaces.Box(-np.inf, np.inf, shape=(k, NODE_FEATURES), dtype=np.float32),
            "mask": spaces.Box(0, 1, shape=(k,), dtype=np.int8),
        })
        self._act_space = spaces.Discrete(9)
        self._seed = 0

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    def _observations(self, obs):
        out = {}
        for i, name in enumerate(self.agents):
            idx = obs.neighbors[0, i]
            m = obs.mask[0, i]
            f = obs.features[0][idx] * m[:, None]
            out[name] = {"features": f.astype(np.float32), "mask": m.astype(np.int8)}
        return out

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seed = int(seed)
        else:
            self._seed += 1
        self.agents = list(self.possible_agents)
        obs = self._vec.reset([self._seed])
        return self._observations(obs), {a: {} for a in self.agents}

    def step(self, actions):
        acts = np.array([[int(actions[a]) for a in self.possible_agents]], dtype=np.uint8)
        r = self._vec.step(acts)
        obs = self._observations(r.obs)
        rewards = {a: float(r.reward[0]) for a in self.agents}
        terminations = {a: False for a in self.agents}
        truncations = {a: bool(r.done[0]) for a in self.agents}
        infos = {a: {"linked": bool(r.linked[0])} for a in self.agents}
        if r.done[0]:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self):
        obs = self._vec.observe()
        return obs.features[0].copy()

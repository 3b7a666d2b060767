"""Batched environments: ``E`` episodes of the Rust task model stepped in one call.

Shapes, for ``E`` envs, ``N`` agents, ``V = N + 2`` nodes (agents, then T1, T2) and
neighborhood size ``K``:

- ``features``  float32 ``[E, V, 9]``: raw node features (layout ``FEATURE_NAMES`` for
  observation ``"v1"``, ``FEATURE_NAMES_V2`` for the size-free ``"v2"``: capped degree
  instead of the node id)
- ``neighbors`` int32   ``[E, V, K]``: node v's one-hop neighborhood, self first, then ascending,
  padded with v itself
- ``mask``      bool    ``[E, V, K]``: True for a real member
- ``adjacency`` bool    ``[E, V, V]``: the communication graph, no self loops
- ``active``    bool    ``[E, N]``
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ._core import NODE_FEATURES, BatchEnv


@dataclass
class Observation:
    features: np.ndarray
    neighbors: np.ndarray
    mask: np.ndarray
    adjacency: np.ndarray
    active: np.ndarray


@dataclass
class StepResult:
    obs: Observation
    reward: np.ndarray  # float32 [E], the paper's overall reward
    linked: np.ndarray  # bool [E], a T1-T2 path exists
    done: np.ndarray  # bool [E]
    base: np.ndarray  # float32 [E], R_base
    centroid_penalty: np.ndarray  # float32 [E], P_cent


class VecEnv:
    """``n_envs`` bridging episodes. ``config`` is a ``bridging::TaskConfig`` as a dict (or None
    for the paper's setup with ``n_agents`` agents). ``observation``: ``"v1"``, ``"v2"`` or
    ``"v3"``. ``threads``: how many threads step, observe and label the batch (default: every
    core; the results are the same for any number)."""

    def __init__(self, n_envs: int, n_agents: int = 3, neighborhood_size: Optional[int] = None,
                 config: Optional[dict] = None, observation: str = "v1", threads: Optional[int] = None):
        cfg = json.dumps(config) if config is not None else None
        self._env = BatchEnv(n_envs, n_agents, neighborhood_size, cfg, observation, threads)
        self.observation = self._env.observation
        self.threads = self._env.threads
        self.n_envs = self._env.n_envs
        self.n_agents = self._env.n_agents
        self.n_nodes = self._env.n_nodes
        self.neighborhood_size = self._env.neighborhood_size
        self.episode_steps = self._env.episode_steps
        self.comm_range = self._env.comm_range
        self.step_size = self._env.step_size

    @property
    def config(self) -> dict:
        return json.loads(self._env.config_json())

    def reset(self, seeds: Sequence[int]) -> Observation:
        self._env.reset([int(s) for s in seeds])
        return self.observe()

    def observe(self) -> Observation:
        e, v, k, n = self.n_envs, self.n_nodes, self.neighborhood_size, self.n_agents
        f, nb, m, adj, act = self._env.observe()
        return Observation(
            features=np.frombuffer(f, dtype="<f4").reshape(e, v, NODE_FEATURES),
            neighbors=np.frombuffer(nb, dtype="<i4").reshape(e, v, k),
            mask=np.frombuffer(m, dtype=np.uint8).reshape(e, v, k).astype(bool),
            adjacency=np.frombuffer(adj, dtype=np.uint8).reshape(e, v, v).astype(bool),
            active=np.frombuffer(act, dtype=np.uint8).reshape(e, n).astype(bool),
        )

    def step(self, actions: np.ndarray) -> StepResult:
        a = np.ascontiguousarray(actions, dtype=np.uint8)
        if a.shape != (self.n_envs, self.n_agents):
            raise ValueError(f"actions must have shape {(self.n_envs, self.n_agents)}, got {a.shape}")
        r, linked, done, base, cent = self._env.step(a.tobytes())
        return StepResult(
            obs=self.observe(),
            reward=np.frombuffer(r, dtype="<f4"),
            linked=np.frombuffer(linked, dtype=np.uint8).astype(bool),
            done=np.frombuffer(done, dtype=np.uint8).astype(bool),
            base=np.frombuffer(base, dtype="<f4"),
            centroid_penalty=np.frombuffer(cent, dtype="<f4"),
        )

    def heuristic_actions(self) -> np.ndarray:
        """The relay heuristic's (centralized) actions, int64 ``[E, N]``."""
        b = self._env.heuristic_actions()
        return np.frombuffer(b, dtype=np.uint8).reshape(self.n_envs, self.n_agents).astype(np.int64)

    def set_active(self, env: int, agent: int, active: bool) -> None:
        self._env.set_active(env, agent, active)

    def set_agent_position(self, env: int, agent: int, x: float, y: float) -> None:
        """Moves an agent without a decision (clamped to the map); its graph follows."""
        self._env.set_agent_position(env, agent, float(x), float(y))

    def positions(self, env: int):
        """(agents [(x, y)], targets [(x, y)], t) of env ``env``."""
        return self._env.positions(env)

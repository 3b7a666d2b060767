"""Replay of whole episodes: the stacked graph observations of every step, kept as sequences so
the LSTM is trained on the same temporal context it acts with."""

from __future__ import annotations

import numpy as np

FIELDS = ("feats", "neighbors", "mask", "actions", "rewards", "linked", "active")


class EpisodeReplay:
    """A ring buffer of ``capacity`` episodes of ``steps`` decisions, all of one swarm size.

    Per episode: ``feats [T,V,9]`` f32, ``neighbors [T,V,K]`` i8, ``mask [T,V,K]`` uint8 (0/1, or ``Randomizer.mask``'s codes, ``dgn.model.mask_codes``) for the
    observations before each decision (as the policy saw them, randomization included),
    ``actions [T,N]`` i8, ``rewards [T]`` f32 (scaled), ``linked [T]`` bool, ``active [T,N]``
    bool (agents in the graph at that decision; the others' actions are not trained on).
    """

    def __init__(self, capacity: int, steps: int, n_nodes: int, k: int, n_agents: int):
        self.capacity, self.size, self.next = capacity, 0, 0
        self.feats = np.zeros((capacity, steps, n_nodes, 9), np.float32)
        self.neighbors = np.zeros((capacity, steps, n_nodes, k), np.int8)
        self.mask = np.zeros((capacity, steps, n_nodes, k), np.uint8)
        self.actions = np.zeros((capacity, steps, n_agents), np.int8)
        self.rewards = np.zeros((capacity, steps), np.float32)
        self.linked = np.zeros((capacity, steps), bool)
        self.active = np.ones((capacity, steps, n_agents), bool)

    def add(self, feats, neighbors, mask, actions, rewards, linked, active=None):
        """Adds a batch of episodes (leading dim E)."""
        for e in range(feats.shape[0]):
            i = self.next
            self.feats[i], self.neighbors[i], self.mask[i] = feats[e], neighbors[e], mask[e]
            self.actions[i], self.rewards[i], self.linked[i] = actions[e], rewards[e], linked[e]
            self.active[i] = True if active is None else active[e]
            self.next = (i + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, count: int, with_linked: bool = False):
        """``count`` episodes drawn with replacement; ``with_linked`` appends their ``linked [T]``."""
        idx = rng.integers(0, self.size, size=count)
        out = (self.feats[idx], self.neighbors[idx].astype(np.int64), self.mask[idx], self.actions[idx].astype(np.int64),
               self.rewards[idx], self.active[idx])
        return out + (self.linked[idx],) if with_linked else out

    def state(self) -> dict:
        return {"size": self.size, "next": self.next, **{k: getattr(self, k) for k in FIELDS}}

    def load_state(self, d) -> None:
        self.size, self.next = int(d["size"]), int(d["next"])
        for k in FIELDS:
            if k in d:
                getattr(self, k)[...] = d[k]

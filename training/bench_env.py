"""Environment steps per second: the Rust task model through the bindings vs a numpy step,
and the bindings on one thread vs every core.

    python training/bench_env.py [--steps 2000] [--repeats 5]

``NumpyBridging`` is the one Python implementation of the dynamics in this repository, and
it exists only as this benchmark's reference: the same step as ``bridging::Env::step``
(agents move one step, clamped to the map; each target takes a uniformly random move among
the 8 that keep it inside the map and the pair's separation in [0.5, 0.7]; disk graph at
range 0.25; reward from the largest component, the T1-T2 path and the centroid distance),
vectorized over environments, plus the same observation arrays the bindings return (node
features, padded neighborhoods, masks, adjacency). Its random numbers differ from the Rust
generator's, so trajectories differ; the work per step is the same.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import bridging_py as bp

MOVES = np.array([[dx, dy] for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)], np.float64)
SIGNS = np.array([[i // 3 - 1, i % 3 - 1] for i in range(9)], np.float64)


class NumpyBridging:
    def __init__(self, n_envs: int, n_agents: int = 3, seed: int = 0, comm_range=0.25, step=0.05, min_sep=0.5, max_sep=0.7,
                 bonus=100.0):
        self.e, self.n, self.v = n_envs, n_agents, n_agents + 2
        self.k = self.v
        self.r, self.step_len, self.lo, self.hi, self.bonus = comm_range, step, min_sep, max_sep, bonus
        self.rng = np.random.default_rng(seed)
        starts = 0.52 + (np.arange(n_agents) - (n_agents - 1) / 2) * 0.1
        self.starts = np.stack([np.full(n_agents, 0.1), starts], -1)

    def reset(self):
        self.agents = np.repeat(self.starts[None], self.e, 0).copy()
        self.last = np.full((self.e, self.n), 4)
        t = np.zeros((self.e, 2, 2))
        todo = np.ones(self.e, bool)
        while todo.any():
            cand = self.rng.random((int(todo.sum()), 2, 2))
            d = np.linalg.norm(cand[:, 0] - cand[:, 1], axis=-1)
            ok = (d >= self.lo) & (d <= self.hi)
            idx = np.flatnonzero(todo)[ok]
            t[idx] = cand[ok]
            todo[idx] = False
        self.targets = t
        self.t = 0
        return self.observe()

    def _move_target(self, k: int):
        me = self.targets[:, k][:, None, :] + MOVES[None] * self.step_len  # [E,8,2]
        other = self.targets[:, 1 - k][:, None, :]
        d = np.linalg.norm(me - other, axis=-1)
        ok = (me >= 0).all(-1) & (me <= 1).all(-1) & (d >= self.lo) & (d <= self.hi)  # [E,8]
        cnt = ok.sum(1)
        pick = (self.rng.random(self.e) * np.maximum(cnt, 1)).astype(int)
        order = np.cumsum(ok, 1) - 1
        choice = np.argmax(ok & (order == pick[:, None]), 1)
        new = me[np.arange(self.e), choice]
        self.targets[:, k] = np.where((cnt > 0)[:, None], new, self.targets[:, k])

    def step(self, actions):
        self.agents = np.clip(self.agents + SIGNS[actions] * self.step_len, 0.0, 1.0)
        self.last = actions
        self._move_target(0)
        self._move_target(1)
        self.t += 1
        pos = np.concatenate([self.agents, self.targets], 1)  # [E,V,2]
        adj = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) <= self.r
        reach = adj.copy()  # includes self loops
        for _ in range(self.v):
            reach = reach | (np.einsum("eij,ejk->eik", reach.astype(np.uint8), adj.astype(np.uint8)) > 0)
        linked = reach[:, self.n, self.n + 1]
        base = reach.sum(-1).max(-1) / self.v
        cent = np.linalg.norm(self.agents.mean(1) - self.targets.mean(1), axis=-1)
        reward = np.where(linked, self.bonus, base - cent)
        return self.observe(adj), reward, linked

    def observe(self, adj=None):
        pos = np.concatenate([self.agents, self.targets], 1)
        if adj is None:
            adj = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) <= self.r
        e, v, n = self.e, self.v, self.n
        feats = np.zeros((e, v, 9), np.float32)
        feats[:, n:, 0] = 1
        feats[:, :, 1] = np.arange(1, v + 1)
        feats[:, :, 2:4] = pos
        feats[:, :n, 4] = self.last
        feats[:, :, 5:7] = self.targets[:, None, 0]
        feats[:, :, 7:9] = self.targets[:, None, 1]
        eye = np.eye(v, dtype=bool)[None]
        nbr_adj = adj & ~eye
        # self first, then neighbors ascending, padded with self
        key = np.where(eye, -1, np.where(nbr_adj, np.arange(v)[None, None], v + np.arange(v)[None, None]))
        order = np.argsort(key, -1, kind="stable")
        count = nbr_adj.sum(-1) + 1
        mask = np.arange(self.k)[None, None] < count[..., None]
        neighbors = np.where(mask, order[..., :self.k], np.arange(v)[None, :, None])
        return feats, neighbors.astype(np.int32), mask, nbr_adj


def bench(fn, steps: int) -> float:
    t = time.perf_counter()
    for i in range(steps):
        fn(i)
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5, help="runs of the thread comparison")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'envs':>6} {'bindings (Rust) env-steps/s':>28} {'numpy env-steps/s':>20} {'ratio':>7}")
    for e in (1, 16, 256):
        steps = max(args.steps // max(1, e // 16), 50)
        acts = rng.integers(0, 9, size=(steps, e, 3))
        vec = bp.VecEnv(e, threads=1)  # one thread, as the numpy step; the cores come below
        vec.reset(range(e))

        def rust(i):
            if (i + 1) % 100 == 0:
                vec.reset(range(i, i + e))
            vec.step(acts[i])

        ref = NumpyBridging(e)
        ref.reset()

        def numpy_step(i):
            if (i + 1) % 100 == 0:
                ref.reset()
            ref.step(acts[i])

        tr = bench(rust, steps)
        tn = bench(numpy_step, steps)
        print(f"{e:>6} {e * steps / tr:>28,.0f} {e * steps / tn:>20,.0f} {tn / tr:>6.1f}x")
    threads(args.repeats)


def threads(repeats: int):
    """A training round's environment work (16 envs: step, observe, relay-heuristic labels) on
    one thread and on every core, interleaved; medians and the worst run over ``repeats``."""
    cores = os.cpu_count() or 1
    print(f"\n16 envs x 100 decisions (step + observe + heuristic labels), 1 thread vs {cores}; "
          f"median (worst) of {repeats} runs, ms")
    print(f"{'agents':>6} {'1 thread':>16} {f'{cores} threads':>16} {'speed-up':>9}")
    for n in (3, 12, 30, 60):
        envs = {t: bp.VecEnv(16, n_agents=n, neighborhood_size=8, observation="v2", threads=t) for t in (1, cores)}
        acts = np.random.default_rng(n).integers(0, 9, size=(100, 16, n))
        times = {t: [] for t in envs}
        for r in range(repeats):
            for t, vec in envs.items():
                vec.reset(range(r * 16, r * 16 + 16))
                start = time.perf_counter()
                for i in range(100):
                    vec.heuristic_actions()
                    vec.step(acts[i])
                times[t].append((time.perf_counter() - start) * 1e3)
        one, many = np.median(times[1]), np.median(times[cores])
        print(f"{n:>6} {one:>9.1f} ({max(times[1]):>5.1f}) {many:>9.1f} ({max(times[cores]):>5.1f}) {one / many:>8.2f}x")


if __name__ == "__main__":
    main()

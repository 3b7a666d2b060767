"""Rollout workers: the environments and the acting network of a training round, in this
process (the default) or as Ray actors (``--ray ADDRESS``); the learner stays where it is.

A round's ``envs`` episodes are split over ``--workers W`` workers in episode order (worker
``w`` plays a contiguous share, the first ``envs % W`` workers one episode more). Every worker
plays its share with

- the round's scenarios: episode ``i`` of the run is ``derive_seed(seed, i, PURPOSE_TRAIN)``,
  whichever worker plays it;
- its own random stream for exploration, DAgger's mixture and domain randomization:
  ``numpy.random.default_rng([seed, PURPOSE_ROLLOUT, first, w])`` (``first``: the run's
  episode count at the round's start), derived afresh every round (nothing to checkpoint, so a
  resumed run continues exactly);
- a copy of the learner's network, loaded from the learner's weights at the start of every
  round (acting on the CPU in an actor, on the learner's device in this process).

The results are gathered in worker order and concatenated, so what the learner sees depends
on the seed and on W, never on where the workers ran: local and Ray give the same round for
the same seed and W by construction (``tests/python/policy/test_ray.py`` checks it).

Ray is used only through its own API (``ray.remote`` actors, ``ray.put`` for the weights,
``ray.get`` of the workers' results in order) and imported only when ``--ray`` is given.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch

import bridging_py as bp

from .model import N_ACTIONS, model_of

PURPOSE_TRAIN = 7  # derive_seed purpose of training scenarios (as dgn.train)
PURPOSE_ROLLOUT = 9  # the workers' random streams


def shares(total: int, workers: int) -> list[tuple[int, int]]:
    """``[lo, hi)`` episode ranges of a round of ``total`` episodes over ``workers``."""
    if workers < 1 or workers > total:
        raise ValueError(f"--workers {workers}: between 1 and the round's {total} episodes ([train]/[imitation] envs)")
    base, extra = divmod(total, workers)
    out, lo = [], 0
    for w in range(workers):
        hi = lo + base + (1 if w < extra else 0)
        out.append((lo, hi))
        lo = hi
    return out


class RolloutWorker:
    """Worker ``index`` of ``workers``: plays its share of every round.

    ``mode`` is ``"train"`` (epsilon-greedy Q-learning acting, ``dgn.train``) or ``"imitate"``
    (DAgger's mixture of the centralized heuristic and the network, the heuristic labelling
    every decision, ``dgn.imitate``). ``threads``: torch threads (an actor sets them; in the
    learner's process they are the learner's); ``env_threads``: the Rust environments' threads
    (None: every core; the results are the same for any count).
    """

    def __init__(self, cfg: dict, seed: int, index: int, workers: int, mode: str, device: str = "cpu",
                 threads: int | None = None, env_threads: int | None = None):
        from .config import neighborhood_of, observation_of, task_sizes
        if threads is not None:
            torch.set_num_threads(threads)
        self.cfg, self.seed, self.index, self.mode = cfg, seed, index, mode
        section = cfg["train"] if mode == "train" else cfg["imitation"]
        self.lo, self.hi = shares(int(section["envs"]), workers)[index]
        self.sizes = task_sizes(cfg)
        obs = observation_of(cfg)
        self.tiebreaks = obs == "v3"
        self.envs = {n: bp.VecEnv(self.hi - self.lo, n_agents=n, neighborhood_size=neighborhood_of(cfg), observation=obs,
                                  threads=env_threads) for n in self.sizes}
        self.device = torch.device(device)
        # Built without touching the caller's torch RNG (a local worker lives in the learner's
        # process); its weights are the learner's from the first round on.
        with torch.random.fork_rng(devices=[]):
            self.model = model_of(cfg, self.sizes[0]).to(self.device)
        self.model.eval()

    def ready(self) -> int:
        return self.index

    def play(self, weights: dict, n: int, first_episode: int, param: float):
        """One round's share at swarm size ``n``. ``first_episode``: the run's episode count at
        the round's start; ``param``: epsilon (train) or beta (imitate). Returns the arrays the
        replay stores (train: the executed actions; imitate: the heuristic's labels), and the
        unscaled return and the coverage per episode."""
        from .episodes import Randomizer, co_located_within, greedy_actions, run_episodes, separated, to_t_on
        self.model.load_state_dict(weights)
        env = self.envs[n]
        rng = np.random.default_rng([self.seed, PURPOSE_ROLLOUT, first_episode, self.index])
        rand = Randomizer(self.cfg.get("randomization"), rng, env.step_size, tiebreaks=self.tiebreaks,
                          message_age=int(self.cfg["model"].get("message_age", 0)))
        seeds = [bp.derive_seed(self.seed, first_episode + self.lo + i, PURPOSE_TRAIN) for i in range(env.n_envs)]
        state = [self.model.initial_state(env.n_envs * n)]
        model, dev = self.model, self.device
        within_d = co_located_within(self.cfg)  # the network's greedy action is the runtime's
        if self.mode == "train":
            eps = param

            @torch.no_grad()
            def policy(obs, f, t):
                q, state[0] = model.act_step(*to_t_on(dev, f, obs.neighbors, obs.mask), state[0], past=rand.past_on(dev))
                a = greedy_actions(q, f, within_d)
                explore = rng.random(a.shape) < eps
                a[explore] = rng.integers(0, N_ACTIONS, size=int(explore.sum()))
                return a

            data, ret, cov = run_episodes(env, seeds, policy, self.cfg["train"]["reward_scale"], rand)
            return data, ret, cov

        im = self.cfg["imitation"]
        beta = param
        steps = env.episode_steps
        labels = np.zeros((env.n_envs, steps, n), np.int8)
        eps = float(im.get("epsilon", 0.0))
        separate = bool(im.get("separate", False))
        look = teacher_of(im, env)

        @torch.no_grad()
        def mixture(obs, f, t):
            expert = np.asarray(env.heuristic_actions(), np.uint8)
            if look is not None:
                expert = look.actions(env, expert, np.asarray(obs.active, bool))
            if separate:
                expert = separated(obs.features[:, :n, 2:4], expert, obs.active, env.step_size).astype(np.uint8)
            labels[:, t] = expert
            q, state[0] = model.act_step(*to_t_on(dev, f, obs.neighbors, obs.mask), state[0], past=rand.past_on(dev))
            a = greedy_actions(q, f, within_d).astype(np.uint8)
            take = rng.random(a.shape) < beta
            a[take] = expert[take]
            explore = rng.random(a.shape) < eps
            a[explore] = rng.integers(0, N_ACTIONS, size=int(explore.sum()))
            return a

        (feats, nbrs, mask, _acts, rew, linked, active), ret, cov = run_episodes(
            env, seeds, mixture, im.get("reward_scale", 0.01), rand)
        return (feats, nbrs, mask, labels, rew, linked, active), ret, cov


def teacher_of(im: dict, env):
    """``[imitation] teacher``: ``"relay"`` (the relay heuristic, the default) or ``"lookahead"``
    (``dgn.lookahead``: the heuristic with a one-step lookahead at up to 3 agents)."""
    from .lookahead import Lookahead, teaches
    return Lookahead(env.config) if teaches(im) else None


def _concat(results):
    """Worker results, in worker order, as one round."""
    data = tuple(np.concatenate([r[0][i] for r in results]) for i in range(len(results[0][0])))
    return data, np.concatenate([r[1] for r in results]), np.concatenate([r[2] for r in results])


def connect_ray(address: str):
    """``ray.init`` for ``--ray ADDRESS``: ``auto`` (the cluster ``ray start`` runs on this
    node), ``local`` (a fresh one-node cluster in this process), ``HOST:PORT`` or
    ``ray://HEAD:10001`` (Ray Client). Ships the ``dgn`` package to the workers
    (``runtime_env`` ``py_modules``); the bindings (``bridging_py``) must be installed on
    every node."""
    try:
        import ray
    except ImportError as e:
        raise SystemExit(f"--ray {address}: Ray is not installed in this Python ({e}); "
                         "pip install -r training/requirements-ray.txt, or train without --ray") from e
    if not ray.is_initialized():
        here = os.path.dirname(os.path.abspath(__file__))
        ray.init(address=address, runtime_env={"py_modules": [here]})
    return ray


class Rollouts:
    """The workers of a run: ``play(model, ...)`` runs one round on all of them and returns it
    in worker order (see the module's doc)."""

    def __init__(self, cfg: dict, seed: int, mode: str, workers: int = 1, ray_address: str | None = None,
                 threads: int | None = None, worker_cpus: float = 1.0, device: str = "cpu"):
        self.workers_n, self.ray_address = workers, ray_address
        section = cfg["train"] if mode == "train" else cfg["imitation"]
        shares(int(section["envs"]), workers)  # refuses a worker count the round cannot split
        if ray_address is None:
            self.ray = None
            self.workers = [RolloutWorker(cfg, seed, w, workers, mode, device) for w in range(workers)]
        else:
            self.ray = connect_ray(ray_address)
            cpus = float(self.ray.cluster_resources().get("CPU", 0.0))
            if workers * worker_cpus > cpus:
                print(f"(warning: {workers} workers x {worker_cpus} CPUs > the cluster's {cpus:g} CPUs: the workers "
                      f"that do not fit wait for CPUs; --worker-cpus {cpus / workers:g} would place them all)", flush=True)
            actor = self.ray.remote(num_cpus=worker_cpus)(RolloutWorker)
            env_threads = max(1, int(worker_cpus))
            self.workers = [actor.remote(cfg, seed, w, workers, mode, "cpu", threads, env_threads) for w in range(workers)]
            # Started (a process each, importing torch) before the first round, so round times
            # are rounds; a worker the cluster cannot place (too few CPUs) waits here.
            t0 = time.time()
            self.ray.get([w.ready.remote() for w in self.workers])
            self.startup_s = time.time() - t0

    def describe(self) -> str:
        where = ("in this process" if self.ray is None else
                 f"as Ray actors (--ray {self.ray_address}, {self.startup_s:.1f} s to start them)")
        return f"{self.workers_n} rollout worker{'s' if self.workers_n > 1 else ''} {where}"

    def play(self, model: torch.nn.Module, n: int, first_episode: int, param: float):
        if self.ray is None:
            weights = model.state_dict()
            return _concat([w.play(weights, n, first_episode, param) for w in self.workers])
        weights = self.ray.put({k: v.detach().cpu() for k, v in model.state_dict().items()})
        return _concat(self.ray.get([w.play.remote(weights, n, first_episode, param) for w in self.workers]))

"""Demonstration-assisted training by imitation: DAgger on the centralized relay heuristic
(or, with ``[imitation] teacher = "lookahead"``, on ``dgn.lookahead``, the heuristic with a
one-step lookahead at up to 3 agents).

    python -m dgn.imitate --config configs/imitate.toml --seed 1 --run-dir RUN [--export DIR]

The same network as ``dgn.train`` (the executed policy stays one-hop: each agent sees its own
neighborhood and its neighbors' latents, nothing else), trained to predict the action the
*centralized* relay heuristic (``bridging::heuristic::RelayHeuristic``, which reads every
position) takes in the state the swarm is actually in:

- every round plays ``envs`` episodes of one swarm size, drawn from ``[task] agents`` with
  ``[imitation] size_weights``; at every decision each agent executes the heuristic's action
  with probability ``beta`` (decaying ``beta_start -> beta_end`` over ``beta_decay_rounds``)
  and the network's greedy action otherwise (DAgger's mixture policy), so the data covers the
  states the network itself leads the swarm into, not only the heuristic's own;
- every decision is labelled with the heuristic's action for the true state (the network sees
  the randomized observation, ``[randomization]`` as in ``dgn.train``);
- the episodes are kept per swarm size (``dataset_episodes``, bounded by ``dataset_mb``) and
  every update is the cross-entropy of the network's action scores (the dueling head's
  output, which the runtime takes the argmax of) against the labels over whole episodes, the
  LSTM unrolled from each episode's start;
- ``best.pt`` is the best mean greedy coverage over ``[eval] validation_sizes`` on the clean
  validation scenarios (seed 1000), in ``dgn.train``'s format, so ``dgn.export`` writes it.

Rollouts: a round's episodes are played by ``--workers W`` rollout workers (``dgn.rollout``:
the environments and a copy of the acting network), in this process by default or as Ray
actors with ``--ray ADDRESS``; the same seed and W give the same run either way.

It resumes from ``RUN/ckpt.pt`` (network, optimizer, counters, RNG, wall time, best score);
the dataset is not checkpointed (at 60 agents it is gigabytes): a resumed run refills it
from new rounds, played with the resumed network and beta.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
import torch.nn.functional as F

from .model import N_ACTIONS, model_of
from .replay import EpisodeReplay
from .lookahead import Lookahead, coverage as lookahead_coverage, teaches
from .episodes import separated  # noqa: F401 (dgn.imitate's name; used by the rollout workers)
from .rollout import Rollouts
from .train import (device, heuristic_eval, make_env, observation_of, plot_safely, resumed_best, run_cli, schedule,
                    task_sizes, tensor, validation_sizes)
from .train import Trainer as _Trainer

BYTES_PER_NODE_STEP = 9 * 4 + 2 * 8  # features f32, neighbors i8 and mask bool at K = 8


def nearest_other(xy: np.ndarray, active: np.ndarray) -> np.ndarray:
    """``[..., N]``: the Chebyshev distance (map units) from each agent's observed position to
    the nearest other active agent's (inf when there is none)."""
    d = np.abs(xy[..., :, None, :] - xy[..., None, :, :]).max(-1)  # [..., N, N]
    n = xy.shape[-2]
    return np.where(np.eye(n, dtype=bool) | ~active[..., None, :], np.inf, d).min(-1)


def crowded(xy: np.ndarray, active: np.ndarray, distance: float) -> np.ndarray:
    """``[..., N]``: active agents with another active agent within ``distance`` of their
    observed position: the decisions where two agents can come to one point, weighted
    ``near_weight`` in the loss; within ``merged_distance`` (agents at one point, as observed
    through the position noise), ``merged_weight``."""
    return (nearest_other(xy, active) <= distance + 1e-6) & active


def first_link_window(linked: np.ndarray, before: int, after: int) -> np.ndarray:
    """``[E, T]`` bool from ``linked [E, T]``: the decisions from ``before`` ahead of each
    episode's first linked decision to ``after`` past it, where a fresh chain forms and is
    easily broken again (training/README, "The decisions around the first link"), weighted
    ``first_link_weight`` in the loss. An episode that never links has none."""
    t = np.arange(linked.shape[1])
    first = linked.argmax(1)[:, None]
    return linked.any(1)[:, None] & (t >= first - before) & (t <= first + after)


def size_weights(cfg: dict, sizes: list[int]) -> np.ndarray:
    w = cfg["imitation"].get("size_weights")
    w = np.ones(len(sizes)) if w is None else np.asarray(w, np.float64)
    if len(w) != len(sizes) or (w <= 0).any():
        raise ValueError(f"[imitation] size_weights: {len(sizes)} positive weights expected (one per [task] agents), got {list(w)}")
    return w / w.sum()


class Imitator:
    """The DAgger loop; checkpoint and ``best.pt`` formats are ``dgn.train.Trainer``'s."""

    def __init__(self, cfg: dict, seed: int, run_dir: str, config_dir: str = "."):
        self.cfg, self.seed, self.run_dir = cfg, seed, run_dir
        os.makedirs(run_dir, exist_ok=True)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.sizes = task_sizes(cfg)
        self.weights = size_weights(cfg, self.sizes)
        im = cfg["imitation"]
        obs = observation_of(cfg)
        if obs == "v1" and len(self.sizes) > 1:
            raise ValueError("observation v1 depends on the swarm size: train several sizes with observation = \"v2\" or \"v3\"")
        self.online = model_of(cfg, self.sizes[0]).to(device())
        self.opt = torch.optim.Adam(self.online.parameters(), lr=im["lr"])
        e = make_env(cfg, 1, self.sizes[0])  # the task's dimensions; the rollout workers hold the envs
        self.steps, self.k = e.episode_steps, e.neighborhood_size
        self.rollouts = None  # dgn.rollout.Rollouts: one local worker unless use_rollouts() says otherwise
        self.data = {}
        for n in self.sizes:
            per_episode = self.steps * (n + 2) * BYTES_PER_NODE_STEP
            cap = max(im["envs"], min(im["dataset_episodes"], int(im["dataset_mb"] * 2**20 // per_episode)))
            self.data[n] = EpisodeReplay(cap, self.steps, n + 2, self.k, n)
        self.episodes = self.updates = self.rounds = 0
        self.elapsed, self.best = 0.0, float("-inf")
        self.init_from = None
        if im.get("init_from"):
            self.start_from(os.path.join(config_dir, im["init_from"]), im.get("init_reset_columns", []))

    def start_from(self, path: str, reset_columns: list[int]):
        """Warm start (``[imitation] init_from``, relative to the config file): the network of
        another run's ``best.pt``, with the first layer's weights on ``reset_columns`` set to
        zero (columns whose meaning this run's observation changes: the network starts as the
        old one deprived of them), zero weights on derived inputs the source did not have, and
        this run's normalization. A resumed run's checkpoint replaces all of it."""
        ck = torch.load(path, weights_only=False, map_location=device())
        state = {k: v for k, v in ck["online"].items() if not k.endswith(("norm.offset", "norm.scale"))}
        # A first layer that reads more derived inputs than the source's (relative_tiebreak):
        # the extra inputs, appended last, start with zero weights.
        key = "encoder.embed.0.weight"
        want = self.online.state_dict()[key]
        if key in state and state[key].shape[0] == want.shape[0] and state[key].shape[1] < want.shape[1]:
            pad = torch.zeros(want.shape[0], want.shape[1] - state[key].shape[1], device=state[key].device)
            state[key] = torch.cat([state[key], pad], dim=1)
        missing, unexpected = self.online.load_state_dict(state, strict=False)
        if unexpected or any(not k.endswith(("norm.offset", "norm.scale")) for k in missing):
            raise ValueError(f"{path}: not this network (missing {missing}, unexpected {unexpected})")
        with torch.no_grad():
            for c in reset_columns:
                self.online.encoder.embed[0].weight[:, int(c)] = 0.0
        self.init_from = {"path": os.path.relpath(path), "episodes": ck.get("episodes"), "reset_columns": list(reset_columns)}
        print(f"warm start from {path} (its first layer's weights on columns {list(reset_columns)} zeroed)", flush=True)

    def checkpoint(self):
        ck = {"online": self.online.state_dict(), "opt": self.opt.state_dict(), "episodes": self.episodes,
              "updates": self.updates, "rounds": self.rounds, "elapsed": self.elapsed, "best": self.best,
              "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "cfg": self.cfg, "seed": self.seed}
        tmp = os.path.join(self.run_dir, "ckpt.pt.tmp")
        torch.save(ck, tmp)
        os.replace(tmp, os.path.join(self.run_dir, "ckpt.pt"))

    def load(self):
        ck = torch.load(os.path.join(self.run_dir, "ckpt.pt"), weights_only=False, map_location=device())
        self.online.load_state_dict(ck["online"])
        self.opt.load_state_dict(ck["opt"])
        self.episodes, self.updates, self.rounds = ck["episodes"], ck["updates"], ck["rounds"]
        self.elapsed, self.best = ck["elapsed"], resumed_best(ck, self.cfg)
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        print(f"resumed at round {self.rounds}, episode {self.episodes}, {self.updates} updates, "
              f"{self.elapsed / 60:.1f} min trained (the dataset refills from new rounds)", flush=True)

    use_rollouts = _Trainer.use_rollouts
    log = _Trainer.log
    evaluate_and_keep_best = _Trainer.evaluate_and_keep_best

    def beta(self) -> float:
        im = self.cfg["imitation"]
        return schedule(im["beta_start"], im["beta_end"], im["beta_decay_rounds"], self.rounds)

    def lr(self) -> float:
        im = self.cfg["imitation"]
        return schedule(im["lr"], im.get("lr_end", im["lr"]), im.get("lr_decay_updates", 1), self.updates)

    def play_round(self, n: int, beta: float):
        """One round of episodes at swarm size ``n``, played by the rollout workers
        (``dgn.rollout``, one in this process by default): the mixture policy acts, the
        heuristic labels."""
        if self.rollouts is None:
            self.rollouts = Rollouts(self.cfg, self.seed, "imitate", device=str(device()))
        (feats, nbrs, mask, labels, rew, linked, active), ret, cov = self.rollouts.play(
            self.online, n, self.episodes, beta)
        self.data[n].add(feats, nbrs, mask, labels, rew, linked, active)
        self.episodes += len(cov)
        return cov, ret

    def update(self):
        im = self.cfg["imitation"]
        sizes = [n for n in self.sizes if self.data[n].size > 0]
        w = np.array([self.weights[self.sizes.index(n)] for n in sizes])
        n = int(sizes[self.rng.choice(len(sizes), p=w / w.sum())])
        # Larger swarms hold more agent-decisions per episode: fewer episodes per batch.
        bsz = max(2, int(round(im["batch_agent_decisions"] / (n * self.steps))))
        feats, nbrs, mask, labels, _rew, active, linked = self.data[n].sample(self.rng, bsz, with_linked=True)
        ft, nb, mk = tensor(feats), tensor(nbrs), tensor(mask.astype(np.float32))
        q, _ = self.online.unroll(ft, nb, mk)
        w = active.astype(np.float32)
        near, at_one = float(im.get("near_weight", 1.0)), float(im.get("merged_weight", 1.0))
        if near != 1.0 or at_one != 1.0:
            # crowded() at two distances, from one distance matrix (inactive agents weigh 0 already).
            d = nearest_other(feats[:, :, :n, 2:4], active)
            factor = np.where(d <= float(im.get("near_distance", 0.1)) + 1e-6, near, 1.0)
            if at_one != 1.0:
                factor = np.where(d <= float(im.get("merged_distance", 0.02)) + 1e-6, at_one, factor)
            w = w * factor
        fresh = float(im.get("first_link_weight", 1.0))
        if fresh != 1.0:
            before, after = (int(v) for v in im.get("first_link_window", [1, 4]))
            w = w * np.where(first_link_window(linked, before, after), fresh, 1.0)[:, :, None]
        w = tensor(w.astype(np.float32)).reshape(-1)
        y = tensor(labels).reshape(-1)
        ce = F.cross_entropy(q.reshape(-1, N_ACTIONS), y, reduction="none")
        loss = (ce * w).sum() / w.sum().clamp(min=1.0)
        with torch.no_grad():
            agree = ((q.argmax(-1).reshape(-1) == y).float() * w).sum() / w.sum().clamp(min=1.0)
        for g in self.opt.param_groups:
            g["lr"] = self.lr()
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.online.parameters(), im["grad_clip"])
        self.opt.step()
        self.updates += 1
        return float(loss), float(agree)

    def train(self, max_minutes_override=None):
        im = self.cfg["imitation"]
        max_minutes = max_minutes_override if max_minutes_override is not None else im["max_minutes"]
        start, elapsed0, last_ck = time.time(), self.elapsed, time.time()
        smoke = im["max_rounds"] < 20
        if smoke:
            print(f"(a smoke run: {im['max_rounds']} rounds, far too few to learn anything; it checks the pipeline, "
                  f"not the policy)", flush=True)
        if self.rounds == 0:
            self.report_references()
        while self.rounds < im["max_rounds"] and self.elapsed < max_minutes * 60:
            t0 = time.time()
            beta = self.beta()
            n = int(self.sizes[self.rng.choice(len(self.sizes), p=self.weights)])
            cov, ret = self.play_round(n, beta)
            self.rounds += 1
            stats = [self.update() for _ in range(im["updates_per_round"])]
            self.elapsed = elapsed0 + (time.time() - start)
            loss, agree = float(np.mean([s[0] for s in stats])), float(np.mean([s[1] for s in stats]))
            rec = {"kind": "train", "episodes": self.episodes, "updates": self.updates, "rounds": self.rounds,
                   "minutes": self.elapsed / 60, "beta": beta, "lr": self.lr(), "n_agents": n,
                   "coverage_pct": float(cov.mean()), "return_mean": float(ret.mean()), "loss": loss, "agreement": agree,
                   "round_s": time.time() - t0}
            self.log(rec)
            if self.rounds % 10 == 0 or smoke:
                print(f"round {self.rounds:5d} | ep {self.episodes:6d} | {self.elapsed / 60:5.1f} min | N {n:2d} | beta {beta:.2f} | "
                      f"cov {cov.mean():5.1f} % | loss {loss:.4f} | agree {agree * 100:5.1f} % | {rec['round_s']:.2f} s/round",
                      flush=True)
            if self.rounds % im["eval_every_rounds"] == 0:
                self.evaluate_and_keep_best()
            if time.time() - last_ck > im["checkpoint_every_s"]:
                self.checkpoint()
                plot_safely(self.run_dir)
                last_ck = time.time()
        self.evaluate_and_keep_best()
        self.checkpoint()
        plot_safely(self.run_dir)
        print(f"done: {self.rounds} rounds, {self.episodes} episodes, {self.updates} updates, {self.elapsed / 60:.1f} min, "
              f"best validation score {self.best:.2f} %", flush=True)

    def report_references(self):
        """The teacher's coverage on the validation scenarios, for the record (with
        ``teacher = "lookahead"``, also the lookahead's where it applies)."""
        ev = self.cfg["eval"]
        look = teaches(self.cfg["imitation"])
        for n in validation_sizes(self.cfg):
            cov = heuristic_eval(ev["validation_seed"], ev["scenarios"], n)["coverage_pct"]
            self.log({"kind": "teacher", "n_agents": n, "coverage_pct": cov})
            print(f"teacher (relay heuristic, centralized) on the validation scenarios: {n} agents {cov:.2f} %", flush=True)
            if look and n <= Lookahead.MAX_AGENTS:
                cov = float(lookahead_coverage(ev["validation_seed"], ev["scenarios"], n, True).mean())
                self.log({"kind": "teacher", "teacher": "lookahead", "n_agents": n, "coverage_pct": cov})
                print(f"teacher (the relay heuristic with a one-step lookahead, dgn.lookahead): {n} agents {cov:.2f} %", flush=True)


def main(argv=None):
    run_cli(argv, __doc__, "imitation", lambda cfg, seed, run_dir, config_path: Imitator(cfg, seed, run_dir, os.path.dirname(config_path)))


if __name__ == "__main__":
    main()

"""Train DGN on the bridging task, from a config file and a seed; resumable; exports a bundle.

    python -m dgn.train --config configs/paper.toml --seed 1 --run-dir RUN [--export DIR]

RUN receives ``metrics.jsonl`` (one line per round and per evaluation), ``ckpt.pt`` +
``replay.npz`` (the latest state, for ``--resume``, which is the default when they exist),
``best.pt`` (the best validation coverage so far) and ``learning_curve.png``.

Algorithm (the paper's "Learning Approach", made concrete):
- CTDE with one set of parameters shared by all agents; team reward for every agent.
- Double Q-learning with a soft-updated target network and n-step returns, on sequences: the
  replay holds whole episodes of stacked graph observations and every update unrolls the LSTM
  over them from the episode start (so the recurrent state is exact, no stored state).
- Epsilon-greedy acting in ``envs`` parallel episodes through the Rust env (bridging_py.VecEnv).
- Demonstrations (when ``[demonstrations] episodes > 0``): episodes of the centralized relay
  heuristic go into a separate buffer, the net is pretrained on them (TD loss + a supervised
  loss on the demonstrated actions: cross-entropy over the Q-values, or the DQfD large margin),
  then each batch mixes a decaying share of them. The manifest records this.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
import tomllib

import numpy as np
import torch
import torch.nn.functional as F

import bridging_py as bp

from .model import DGN, N_ACTIONS
from .replay import EpisodeReplay

PURPOSE_TRAIN = 7  # derive_seed purpose of training scenarios (the eval protocol uses 0)
PURPOSE_DEMO = 8


def load_config(path: str) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


def to_t(obs_feats, obs_nb, obs_mask):
    return torch.from_numpy(np.array(obs_feats)), torch.from_numpy(obs_nb.astype(np.int64)), \
        torch.from_numpy(obs_mask.astype(np.float32))


@torch.no_grad()
def evaluate(model: DGN, base_seed: int, scenarios: int, n_agents: int) -> dict:
    """Greedy episodes on scenario i = derive_seed(base_seed, i, 0): coverage % and return."""
    env = bp.VecEnv(scenarios, n_agents=n_agents)
    obs = env.reset([bp.derive_seed(base_seed, i, 0) for i in range(scenarios)])
    state = model.initial_state(scenarios * n_agents)
    linked = np.zeros(scenarios)
    ret = np.zeros(scenarios)
    for _ in range(env.episode_steps):
        q, state = model.act_step(*to_t(obs.features, obs.neighbors, obs.mask), state)
        r = env.step(q.argmax(-1).numpy())
        obs = r.obs
        linked += r.linked
        ret += r.reward
    cov = linked / env.episode_steps * 100.0
    return {"coverage_pct": float(cov.mean()), "coverage_std": float(cov.std()), "return_mean": float(ret.mean()),
            "return_std": float(ret.std())}


def heuristic_eval(base_seed: int, scenarios: int, n_agents: int) -> dict:
    env = bp.VecEnv(scenarios, n_agents=n_agents)
    env.reset([bp.derive_seed(base_seed, i, 0) for i in range(scenarios)])
    linked = np.zeros(scenarios)
    ret = np.zeros(scenarios)
    for _ in range(env.episode_steps):
        r = env.step(env.heuristic_actions())
        linked += r.linked
        ret += r.reward
    cov = linked / env.episode_steps * 100.0
    return {"coverage_pct": float(cov.mean()), "return_mean": float(ret.mean()), "return_std": float(ret.std())}


def run_episodes(env: bp.VecEnv, seeds, policy, scale: float):
    """Plays one episode in each env; ``policy(obs, t) -> actions [E,N]``. Returns the arrays
    the replay stores plus the unscaled return and coverage per episode."""
    e, steps = env.n_envs, env.episode_steps
    v, k, n = env.n_nodes, env.neighborhood_size, env.n_agents
    feats = np.zeros((e, steps, v, 9), np.float32)
    nbrs = np.zeros((e, steps, v, k), np.int8)
    mask = np.zeros((e, steps, v, k), bool)
    acts = np.zeros((e, steps, n), np.int8)
    rew = np.zeros((e, steps), np.float32)
    linked = np.zeros((e, steps), bool)
    obs = env.reset(seeds)
    for t in range(steps):
        feats[:, t], nbrs[:, t], mask[:, t] = obs.features, obs.neighbors, obs.mask
        a = policy(obs, t)
        r = env.step(a)
        acts[:, t], rew[:, t], linked[:, t] = a, r.reward * scale, r.linked
        obs = r.obs
    return (feats, nbrs, mask, acts, rew, linked), rew.sum(1) / scale, linked.mean(1) * 100.0


def td_loss(online: DGN, target: DGN, batch, cfg: dict, demo_count: int):
    """n-step double-Q Huber loss over whole episodes (+ large-margin loss on the first
    ``demo_count`` episodes of the batch, which are demonstrations)."""
    tr, dm = cfg["train"], cfg["demonstrations"]
    gamma, n = tr["gamma"], tr["n_step"]
    feats, nbrs, mask, acts, rew = batch
    ft, nb, mk = torch.from_numpy(feats), torch.from_numpy(nbrs), torch.from_numpy(mask.astype(np.float32))
    a = torch.from_numpy(acts)  # [B,T,N]
    r = torch.from_numpy(rew)  # [B,T]
    q, _ = online.unroll(ft, nb, mk)  # [B,T,N,9]
    with torch.no_grad():
        q_tg, _ = target.unroll(ft, nb, mk)
        b, t_len = r.shape
        # n-step discounted reward sums, zero past the episode's end (treated as terminal).
        rp = F.pad(r, (0, n))
        g = torch.zeros_like(r)
        for j in range(n):
            g = g + (gamma ** j) * rp[:, j:j + t_len]
        a_star = q[:, n:].argmax(-1, keepdim=True)  # online argmax at t+n
        boot = q_tg[:, n:].gather(-1, a_star).squeeze(-1)  # [B,T-n,N]
        boot = F.pad(boot, (0, 0, 0, n))  # no bootstrap past the end
        y = g.unsqueeze(-1) + (gamma ** n) * boot
    q_sa = q.gather(-1, a.unsqueeze(-1)).squeeze(-1)
    loss = F.smooth_l1_loss(q_sa, y)
    margin_loss = torch.zeros(())
    if demo_count > 0:
        qd, ad = q[:demo_count], a[:demo_count]
        if dm.get("loss", "margin") == "cross_entropy":
            # Q-values as logits: pushes the demonstrated action's value above the others
            # without the margin loss's degenerate optimum (all Q equal, loss = margin).
            margin_loss = F.cross_entropy(qd.reshape(-1, N_ACTIONS), ad.reshape(-1))
        else:
            margins = torch.full_like(qd, dm["margin"])
            margins.scatter_(-1, ad.unsqueeze(-1), 0.0)
            margin_loss = ((qd + margins).max(-1).values - qd.gather(-1, ad.unsqueeze(-1)).squeeze(-1)).mean()
        loss = loss + dm["weight"] * margin_loss
    return loss, float(margin_loss)


def git_commit() -> str:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, check=True).stdout.strip()
    except Exception:
        return "unknown"


def schedule(start: float, end: float, span: float, x: float) -> float:
    return end + (start - end) * max(0.0, 1.0 - x / max(span, 1.0))


class Trainer:
    def __init__(self, cfg: dict, seed: int, run_dir: str, config_path: str):
        self.cfg, self.seed, self.run_dir, self.config_path = cfg, seed, run_dir, config_path
        os.makedirs(run_dir, exist_ok=True)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        n = cfg["task"]["n_agents"]
        m = cfg["model"]
        self.n = n
        self.online = DGN(n, m["hidden"], m["heads"], m["lstm"])
        self.target = DGN(n, m["hidden"], m["heads"], m["lstm"])
        self.target.load_state_dict(self.online.state_dict())
        self.opt = torch.optim.Adam(self.online.parameters(), lr=cfg["train"]["lr"])
        self.env = bp.VecEnv(cfg["train"]["envs"], n_agents=n)
        e = self.env
        self.replay = EpisodeReplay(cfg["train"]["replay_capacity"], e.episode_steps, e.n_nodes, e.neighborhood_size, n)
        demo_n = cfg["demonstrations"]["episodes"]
        self.demos = EpisodeReplay(max(demo_n, 1), e.episode_steps, e.n_nodes, e.neighborhood_size, n) if demo_n > 0 else None
        self.episodes = 0
        self.updates = 0
        self.rounds = 0
        self.pretrained = False
        self.elapsed = 0.0  # training seconds over all sessions of this run
        self.best = -1.0

    # ---- checkpoints -------------------------------------------------------------------
    def save(self):
        ck = {"online": self.online.state_dict(), "target": self.target.state_dict(), "opt": self.opt.state_dict(),
              "episodes": self.episodes, "updates": self.updates, "rounds": self.rounds, "pretrained": self.pretrained,
              "elapsed": self.elapsed, "best": self.best, "rng": self.rng.bit_generator.state,
              "torch_rng": torch.get_rng_state(), "cfg": self.cfg, "seed": self.seed}
        tmp = os.path.join(self.run_dir, "ckpt.pt.tmp")
        torch.save(ck, tmp)
        np.savez(os.path.join(self.run_dir, "replay.tmp.npz"), **self.replay.state(),
                 **({f"demo_{k}": v for k, v in self.demos.state().items()} if self.demos else {}))
        os.replace(os.path.join(self.run_dir, "replay.tmp.npz"), os.path.join(self.run_dir, "replay.npz"))
        os.replace(tmp, os.path.join(self.run_dir, "ckpt.pt"))

    def load(self):
        ck = torch.load(os.path.join(self.run_dir, "ckpt.pt"), weights_only=False)
        self.online.load_state_dict(ck["online"])
        self.target.load_state_dict(ck["target"])
        self.opt.load_state_dict(ck["opt"])
        self.episodes, self.updates, self.rounds = ck["episodes"], ck["updates"], ck["rounds"]
        self.pretrained, self.elapsed, self.best = ck["pretrained"], ck["elapsed"], ck["best"]
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        d = np.load(os.path.join(self.run_dir, "replay.npz"))
        self.replay.load_state({k: d[k] for k in ("size", "next", "feats", "neighbors", "mask", "actions", "rewards", "linked")})
        if self.demos is not None:
            self.demos.load_state({k: d["demo_" + k] for k in ("size", "next", "feats", "neighbors", "mask", "actions", "rewards", "linked")})
        print(f"resumed at episode {self.episodes}, {self.updates} updates, {self.elapsed / 60:.1f} min trained", flush=True)

    def log(self, rec: dict):
        with open(os.path.join(self.run_dir, "metrics.jsonl"), "a") as f:
            f.write(json.dumps(rec) + "\n")

    # ---- learning ----------------------------------------------------------------------
    def update(self, demo_ratio: float, demo_only: bool = False):
        tr = self.cfg["train"]
        bsz = tr["batch_episodes"]
        nd = bsz if demo_only else (int(round(bsz * demo_ratio)) if self.demos is not None else 0)
        nd = min(nd, bsz) if self.demos is not None else 0
        parts = []
        if nd > 0:
            parts.append(self.demos.sample(self.rng, nd))
        if bsz - nd > 0:
            parts.append(self.replay.sample(self.rng, bsz - nd))
        batch = tuple(np.concatenate([p[i] for p in parts]) for i in range(5))
        loss, ml = td_loss(self.online, self.target, batch, self.cfg, nd)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.online.parameters(), tr["grad_clip"])
        self.opt.step()
        tau = tr["target_tau"]
        with torch.no_grad():
            for p, pt in zip(self.online.parameters(), self.target.parameters()):
                pt.mul_(1 - tau).add_(p, alpha=tau)
        self.updates += 1
        return float(loss), ml

    def epsilon(self) -> float:
        tr = self.cfg["train"]
        return schedule(tr["eps_start"], tr["eps_end"], tr["eps_decay_episodes"], self.episodes)

    def demo_ratio(self) -> float:
        dm = self.cfg["demonstrations"]
        return schedule(dm["ratio_start"], dm["ratio_end"], dm["ratio_decay_episodes"], self.episodes)

    def collect_demos(self):
        dm = self.cfg["demonstrations"]
        env = bp.VecEnv(min(dm["episodes"], 100), n_agents=self.n)
        done = 0
        covs = []
        while done < dm["episodes"]:
            seeds = [bp.derive_seed(self.seed, done + i, PURPOSE_DEMO) for i in range(env.n_envs)]
            data, ret, cov = run_episodes(env, seeds, lambda obs, t: env.heuristic_actions(), self.cfg["train"]["reward_scale"])
            take = min(env.n_envs, dm["episodes"] - done)
            self.demos.add(*(x[:take] for x in data))
            covs.extend(cov[:take])
            done += take
        print(f"demonstrations: {done} relay-heuristic episodes, coverage {np.mean(covs):.1f} %", flush=True)

    def evaluate_and_keep_best(self):
        ev = self.cfg["eval"]
        res = evaluate(self.online, ev["validation_seed"], ev["scenarios"], self.n)
        rec = {"kind": "eval", "episodes": self.episodes, "updates": self.updates, "minutes": self.elapsed / 60, **res}
        self.log(rec)
        if res["coverage_pct"] > self.best:
            self.best = res["coverage_pct"]
            torch.save({"online": self.online.state_dict(), "cfg": self.cfg, "seed": self.seed, "episodes": self.episodes,
                        "updates": self.updates, "minutes": self.elapsed / 60, "validation": res},
                       os.path.join(self.run_dir, "best.pt"))
        print(f"  eval (validation seed {ev['validation_seed']}): coverage {res['coverage_pct']:.2f} %, "
              f"return {res['return_mean']:.0f}, best {self.best:.2f} %", flush=True)

    def train(self, max_minutes_override=None):
        tr, dm = self.cfg["train"], self.cfg["demonstrations"]
        max_minutes = max_minutes_override if max_minutes_override is not None else tr["max_minutes"]
        session_start = time.time()
        elapsed0 = self.elapsed
        last_ck = time.time()

        def tick():
            self.elapsed = elapsed0 + (time.time() - session_start)

        if self.demos is not None and not self.pretrained:
            self.collect_demos()
            for i in range(dm["pretrain_updates"]):
                loss, ml = self.update(1.0, demo_only=True)
                if (i + 1) % 100 == 0 or i + 1 == dm["pretrain_updates"]:
                    tick()
                    print(f"pretrain {i + 1}/{dm['pretrain_updates']}: loss {loss:.4f} margin {ml:.4f} "
                          f"({self.elapsed / 60:.1f} min)", flush=True)
            self.pretrained = True
            self.evaluate_and_keep_best()
            self.save()

        scale = tr["reward_scale"]
        while self.episodes < tr["max_episodes"] and self.elapsed < max_minutes * 60:
            t0 = time.time()
            eps = self.epsilon()
            state = [self.online.initial_state(self.env.n_envs * self.n)]

            @torch.no_grad()
            def policy(obs, t):
                q, state[0] = self.online.act_step(*to_t(obs.features, obs.neighbors, obs.mask), state[0])
                a = q.argmax(-1).numpy()
                explore = self.rng.random(a.shape) < eps
                a[explore] = self.rng.integers(0, N_ACTIONS, size=int(explore.sum()))
                return a

            seeds = [bp.derive_seed(self.seed, self.episodes + i, PURPOSE_TRAIN) for i in range(self.env.n_envs)]
            data, ret, cov = run_episodes(self.env, seeds, policy, scale)
            self.replay.add(*data)
            self.episodes += self.env.n_envs
            self.rounds += 1
            losses = [self.update(self.demo_ratio())[0] for _ in range(tr["updates_per_round"])]
            tick()
            rec = {"kind": "train", "episodes": self.episodes, "updates": self.updates, "minutes": self.elapsed / 60,
                   "epsilon": eps, "demo_ratio": self.demo_ratio() if self.demos is not None else 0.0,
                   "coverage_pct": float(cov.mean()), "return_mean": float(ret.mean()), "loss": float(np.mean(losses)),
                   "round_s": time.time() - t0}
            self.log(rec)
            if self.rounds % 5 == 0:
                print(f"ep {self.episodes:6d} | {self.elapsed / 60:5.1f} min | eps {eps:.3f} | cov {cov.mean():5.1f} % | "
                      f"return {ret.mean():7.0f} | loss {np.mean(losses):.4f} | {rec['round_s']:.2f} s/round", flush=True)
            if self.rounds % tr["eval_every_rounds"] == 0:
                self.evaluate_and_keep_best()
            if time.time() - last_ck > tr["checkpoint_every_s"]:
                self.save()
                plot_safely(self.run_dir)
                last_ck = time.time()
        self.evaluate_and_keep_best()
        self.save()
        plot_safely(self.run_dir)
        print(f"done: {self.episodes} episodes, {self.updates} updates, {self.elapsed / 60:.1f} min, "
              f"best validation coverage {self.best:.2f} %", flush=True)


def plot_safely(run_dir: str):
    try:
        from .plot import plot_run
        plot_run(run_dir)
    except Exception as e:  # a plotting problem must not stop training
        print(f"(learning curve not written: {e})", file=sys.stderr)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint in --run-dir")
    ap.add_argument("--max-minutes", type=float, default=None, help="override [train] max_minutes")
    ap.add_argument("--export", default=None, help="export the best checkpoint as a bundle to this directory")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = load_config(args.config)
    tr = Trainer(cfg, args.seed, args.run_dir, args.config)
    if not args.fresh and os.path.exists(os.path.join(args.run_dir, "ckpt.pt")):
        tr.load()
    tr.train(args.max_minutes)
    if args.export:
        from .export import export_bundle
        export_bundle(os.path.join(args.run_dir, "best.pt"), args.export, run_dir=args.run_dir, config_path=args.config)


if __name__ == "__main__":
    main()

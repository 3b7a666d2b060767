"""Train DGN on the bridging task, from a config file and a seed; resumable; exports a bundle.

    python -m dgn.train --config configs/paper.toml --seed 1 --run-dir RUN [--export DIR]

RUN receives ``metrics.jsonl`` (one line per round and per evaluation), ``ckpt.pt`` +
``replay.npz`` (the latest state, for ``--resume``, which is the default when they exist),
``best.pt`` (the best validation coverage so far) and ``learning_curve.png``.

Swarm sizes: ``[task] agents = [3, 4, ...]`` draws one size per round (each size has its own
environments and replay; a batch holds episodes of one size); ``[task] n_agents = 3`` is the
single-size form. ``[task] observation`` is ``"v1"`` (node id, size-dependent), ``"v2"``
(size-free) or ``"v3"`` (size-free, with the agents' tie-break, drawn afresh each training
episode), ``neighborhood_size`` the cap K (default N + 2 for one size).

Domain randomization (``[randomization]``, all off when absent; training episodes only,
validation is the clean protocol): position noise and staleness on every observed position,
targets observed up to a fraction of a step off (they move between decisions), agents that
drop out for a while and rejoin (the env's ``active`` mask), waypoints not quite reached.
See ``Randomizer``.

Rollouts: a round's episodes are played by ``--workers W`` rollout workers (``dgn.rollout``:
the environments and a copy of the acting network), in this process by default or as Ray
actors with ``--ray ADDRESS``; the same seed and W give the same run either way.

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
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

import bridging_py as bp

from .config import apply_override, load_config, neighborhood_of, observation_of, task_sizes, validation_sizes
from .device import device, tensor, to_t, use_device
from .model import DGN, N_ACTIONS, model_of
from .replay import EpisodeReplay
from .episodes import Randomizer, co_located_within, greedy_actions, run_episodes, to_t_on  # noqa: F401 (dgn.train's names)
from .rollout import PURPOSE_TRAIN, Rollouts  # PURPOSE_TRAIN: training scenarios' derive_seed purpose (eval: 0)

PURPOSE_DEMO = 8


def make_env(cfg: dict, n_envs: int, n_agents: int) -> bp.VecEnv:
    return bp.VecEnv(n_envs, n_agents=n_agents, neighborhood_size=neighborhood_of(cfg), observation=observation_of(cfg))


@torch.no_grad()
def evaluate(model: DGN, base_seed: int, scenarios: int, n_agents: int, cfg: dict | None = None) -> dict:
    """Greedy episodes on scenario i = derive_seed(base_seed, i, 0): coverage % and return. The
    greedy action is the runtime's: the argmax, or ``[model] co_located_within``'s ranks."""
    env = make_env(cfg, scenarios, n_agents) if cfg is not None else bp.VecEnv(scenarios, n_agents=n_agents)
    obs = env.reset([bp.derive_seed(base_seed, i, 0) for i in range(scenarios)])
    state = model.initial_state(scenarios * n_agents)
    linked = np.zeros(scenarios)
    ret = np.zeros(scenarios)
    within_d = co_located_within(cfg)
    for _ in range(env.episode_steps):
        q, state = model.act_step(*to_t(obs.features, obs.neighbors, obs.mask), state)
        r = env.step(greedy_actions(q, obs.features, within_d))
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


def resumed_best(ck: dict, cfg: dict) -> float:
    """The checkpoint's best score, unless the config now selects by another rule (then every
    evaluation from here on is compared afresh and ``best.pt`` is overwritten at the next)."""
    if ck["cfg"]["eval"].get("targets") != cfg["eval"].get("targets"):
        print("(the selection rule ([eval] targets) changed: best.pt is chosen afresh from here on)", flush=True)
        return float("-inf")
    return ck["best"]


def selection_score(ev: dict, coverage: dict) -> float:
    """What ``best.pt`` maximizes: with ``[eval] targets`` (a coverage % per validation size,
    e.g. the bar to meet), the worst margin over them, min(coverage - target); otherwise
    the mean coverage over the validation sizes."""
    targets = ev.get("targets")
    if targets:
        return float(min(coverage[n] - float(targets[str(n)]) for n in coverage))
    return float(np.mean(list(coverage.values())))


def td_loss(online: DGN, target: DGN, batch, cfg: dict, demo_count: int):
    """n-step double-Q Huber loss over whole episodes (+ large-margin loss on the first
    ``demo_count`` episodes of the batch, which are demonstrations)."""
    tr, dm = cfg["train"], cfg["demonstrations"]
    gamma, n = tr["gamma"], tr["n_step"]
    feats, nbrs, mask, acts, rew, active = batch
    ft, nb, mk = tensor(feats), tensor(nbrs), tensor(mask.astype(np.float32))
    a = tensor(acts)  # [B,T,N]
    r = tensor(rew)  # [B,T]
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
    # Agents out of the graph (dropped out) decided nothing: their Q-values are not trained.
    w = tensor(np.asarray(active, dtype=np.float32))  # [B,T,N]
    wsum = w.sum().clamp(min=1.0)
    loss = (F.smooth_l1_loss(q_sa, y, reduction="none") * w).sum() / wsum
    margin_loss = torch.zeros((), device=loss.device)
    if demo_count > 0:
        qd, ad, wd = q[:demo_count], a[:demo_count], w[:demo_count]
        if dm.get("loss", "margin") == "cross_entropy":
            # Q-values as logits: pushes the demonstrated action's value above the others
            # without the margin loss's degenerate optimum (all Q equal, loss = margin).
            ce = F.cross_entropy(qd.reshape(-1, N_ACTIONS), ad.reshape(-1), reduction="none")
            margin_loss = (ce * wd.reshape(-1)).sum() / wd.sum().clamp(min=1.0)
        else:
            margins = torch.full_like(qd, dm["margin"])
            margins.scatter_(-1, ad.unsqueeze(-1), 0.0)
            ml = (qd + margins).max(-1).values - qd.gather(-1, ad.unsqueeze(-1)).squeeze(-1)
            margin_loss = (ml * wd).sum() / wd.sum().clamp(min=1.0)
        loss = loss + dm["weight"] * margin_loss
    return loss, float(margin_loss)


def schedule(start: float, end: float, span: float, x: float) -> float:
    return end + (start - end) * max(0.0, 1.0 - x / max(span, 1.0))


class Trainer:
    def __init__(self, cfg: dict, seed: int, run_dir: str, config_path: str):
        self.cfg, self.seed, self.run_dir, self.config_path = cfg, seed, run_dir, config_path
        os.makedirs(run_dir, exist_ok=True)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.sizes = task_sizes(cfg)
        self.n = self.sizes[0]  # v1's id normalization (single-size runs)
        obs = observation_of(cfg)
        if obs == "v1" and len(self.sizes) > 1:
            raise ValueError("observation v1 depends on the swarm size: train several sizes with observation = \"v2\"")
        self.online = model_of(cfg, self.n).to(device())
        self.target = model_of(cfg, self.n).to(device())
        self.target.load_state_dict(self.online.state_dict())
        self.opt = torch.optim.Adam(self.online.parameters(), lr=cfg["train"]["lr"])
        tr = cfg["train"]
        e = make_env(cfg, 1, self.sizes[0])  # the task's dimensions; the rollout workers hold the envs
        self.steps, self.k = e.episode_steps, e.neighborhood_size
        # Demonstrations are played here, from the learner's stream; training rounds by the
        # rollout workers (dgn.rollout), each from its own.
        self.rand = Randomizer(cfg.get("randomization"), self.rng, e.step_size, tiebreaks=obs == "v3",
                               message_age=int(cfg["model"].get("message_age", 0)))
        self.rollouts = None  # dgn.rollout.Rollouts: one local worker unless use_rollouts() says otherwise
        cap = max(1, tr["replay_capacity"] // len(self.sizes))
        self.replays = {n: EpisodeReplay(cap, self.steps, n + 2, self.k, n) for n in self.sizes}
        demo_n = cfg["demonstrations"]["episodes"]
        self.demo_per_size = max(1, demo_n // len(self.sizes)) if demo_n > 0 else 0
        self.demos = {n: EpisodeReplay(self.demo_per_size, self.steps, n + 2, self.k, n) for n in self.sizes} if demo_n > 0 else None
        self.episodes = 0
        self.updates = 0
        self.rounds = 0
        self.pretrained = False
        self.elapsed = 0.0  # training seconds over all sessions of this run
        self.best = float("-inf")

    # ---- checkpoints -------------------------------------------------------------------
    def save(self):
        ck = {"online": self.online.state_dict(), "target": self.target.state_dict(), "opt": self.opt.state_dict(),
              "episodes": self.episodes, "updates": self.updates, "rounds": self.rounds, "pretrained": self.pretrained,
              "elapsed": self.elapsed, "best": self.best, "rng": self.rng.bit_generator.state,
              "torch_rng": torch.get_rng_state(), "cfg": self.cfg, "seed": self.seed}
        tmp = os.path.join(self.run_dir, "ckpt.pt.tmp")
        torch.save(ck, tmp)
        arrays = {}
        for n, r in self.replays.items():
            arrays.update({f"r{n}_{k}": v for k, v in r.state().items()})
        for n, r in (self.demos or {}).items():
            arrays.update({f"d{n}_{k}": v for k, v in r.state().items()})
        np.savez(os.path.join(self.run_dir, "replay.tmp.npz"), **arrays)
        os.replace(os.path.join(self.run_dir, "replay.tmp.npz"), os.path.join(self.run_dir, "replay.npz"))
        os.replace(tmp, os.path.join(self.run_dir, "ckpt.pt"))

    def load(self):
        ck = torch.load(os.path.join(self.run_dir, "ckpt.pt"), weights_only=False, map_location=device())
        self.online.load_state_dict(ck["online"])
        self.target.load_state_dict(ck["target"])
        self.opt.load_state_dict(ck["opt"])
        self.episodes, self.updates, self.rounds = ck["episodes"], ck["updates"], ck["rounds"]
        self.pretrained, self.elapsed, self.best = ck["pretrained"], ck["elapsed"], resumed_best(ck, self.cfg)
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        rp = os.path.join(self.run_dir, "replay.npz")
        if os.path.exists(rp):
            d = np.load(rp)
            for n, r in self.replays.items():
                r.load_state({k[len(f"r{n}_"):]: d[k] for k in d.files if k.startswith(f"r{n}_")})
            for n, r in (self.demos or {}).items():
                r.load_state({k[len(f"d{n}_"):]: d[k] for k in d.files if k.startswith(f"d{n}_")})
        else:
            # A checkpoint kept without its replay (e.g. committed to the repository, where the
            # ~100 MB replay does not fit): the network, optimizer and counters resume; the
            # replay refills from new episodes and the demonstrations are collected again.
            print(f"(no {rp}: resuming with an empty replay)", flush=True)
            if self.demos is not None and self.pretrained:
                self.collect_demos()
        print(f"resumed at episode {self.episodes}, {self.updates} updates, {self.elapsed / 60:.1f} min trained", flush=True)

    def log(self, rec: dict):
        with open(os.path.join(self.run_dir, "metrics.jsonl"), "a") as f:
            f.write(json.dumps(rec) + "\n")

    # ---- learning ----------------------------------------------------------------------
    def pick_size(self, buffers: dict) -> int:
        """A swarm size for one batch, in proportion to what its buffer holds."""
        sizes = [n for n in self.sizes if buffers[n].size > 0]
        w = np.array([buffers[n].size for n in sizes], np.float64)
        return int(sizes[self.rng.choice(len(sizes), p=w / w.sum())])

    def update(self, demo_ratio: float, demo_only: bool = False):
        tr = self.cfg["train"]
        bsz = tr["batch_episodes"]
        n = self.pick_size(self.demos if demo_only else self.replays)
        nd = bsz if demo_only else (int(round(bsz * demo_ratio)) if self.demos is not None else 0)
        nd = min(nd, bsz) if self.demos is not None else 0
        parts = []
        if nd > 0:
            parts.append(self.demos[n].sample(self.rng, nd))
        if bsz - nd > 0:
            parts.append(self.replays[n].sample(self.rng, bsz - nd))
        batch = tuple(np.concatenate([p[i] for p in parts]) for i in range(6))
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

    def use_rollouts(self, rollouts: Rollouts):
        self.rollouts = rollouts
        print(f"rollouts: {rollouts.describe()}", flush=True)

    def play(self, n: int, eps: float):
        """One training round of ``[train] envs`` episodes at swarm size ``n``, epsilon-greedy,
        by the rollout workers (one in this process by default)."""
        if self.rollouts is None:
            self.rollouts = Rollouts(self.cfg, self.seed, "train", device=str(device()))
        return self.rollouts.play(self.online, n, self.episodes, eps)

    def epsilon(self) -> float:
        tr = self.cfg["train"]
        return schedule(tr["eps_start"], tr["eps_end"], tr["eps_decay_episodes"], self.episodes)

    def demo_ratio(self) -> float:
        dm = self.cfg["demonstrations"]
        return schedule(dm["ratio_start"], dm["ratio_end"], dm["ratio_decay_episodes"], self.episodes)

    def collect_demos(self):
        covs = {}
        for n in self.sizes:
            env = make_env(self.cfg, min(self.demo_per_size, 50), n)
            done, c = 0, []
            while done < self.demo_per_size:
                seeds = [bp.derive_seed(self.seed * 1000 + n, done + i, PURPOSE_DEMO) for i in range(env.n_envs)]
                data, ret, cov = run_episodes(env, seeds, lambda obs, f, t: env.heuristic_actions(),
                                              self.cfg["train"]["reward_scale"], self.rand)
                take = min(env.n_envs, self.demo_per_size - done)
                self.demos[n].add(*(x[:take] for x in data))
                c.extend(cov[:take])
                done += take
            covs[n] = float(np.mean(c))
        print(f"demonstrations: {self.demo_per_size} relay-heuristic episodes per swarm size, coverage "
              + ", ".join(f"{n} agents {c:.1f} %" for n, c in covs.items()), flush=True)

    def evaluate_and_keep_best(self):
        ev = self.cfg["eval"]
        per = {}
        for n in validation_sizes(self.cfg):
            per[n] = evaluate(self.online, ev["validation_seed"], ev["scenarios"], n, self.cfg)
        score = selection_score(ev, {n: r["coverage_pct"] for n, r in per.items()})
        first = per[validation_sizes(self.cfg)[0]]
        rec = {"kind": "eval", "episodes": self.episodes, "updates": self.updates, "minutes": self.elapsed / 60, **first,
               "score": score, "sizes": {str(n): r["coverage_pct"] for n, r in per.items()}}
        self.log(rec)
        if score > self.best:
            self.best = score
            torch.save({"online": self.online.state_dict(), "cfg": self.cfg, "seed": self.seed, "episodes": self.episodes,
                        "updates": self.updates, "minutes": self.elapsed / 60, "validation": first,
                        "validation_sizes": {str(n): r for n, r in per.items()}, "score": score},
                       os.path.join(self.run_dir, "best.pt"))
        sizes = ", ".join(f"{n} agents {r['coverage_pct']:.2f} %" for n, r in per.items())
        print(f"  eval (validation seed {ev['validation_seed']}, {ev['scenarios']} scenarios): {sizes}; "
              f"score {score:.2f}, best {self.best:.2f}", flush=True)
        return per

    def train(self, max_minutes_override=None):
        tr, dm = self.cfg["train"], self.cfg["demonstrations"]
        max_minutes = max_minutes_override if max_minutes_override is not None else tr["max_minutes"]
        session_start = time.time()
        elapsed0 = self.elapsed
        last_ck = time.time()
        smoke = tr["max_episodes"] < 200

        def tick():
            self.elapsed = elapsed0 + (time.time() - session_start)

        if smoke:
            print(f"(a smoke run: {tr['max_episodes']} episodes, far too few to learn anything; coverage near 0 % "
                  f"and identical validation lines are expected here, it checks the pipeline, not the policy)",
                  flush=True)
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
            n = int(self.sizes[self.rng.integers(len(self.sizes))])
            data, ret, cov = self.play(n, eps)
            self.replays[n].add(*data)
            self.episodes += len(cov)
            self.rounds += 1
            losses = [self.update(self.demo_ratio())[0] for _ in range(tr["updates_per_round"])]
            tick()
            rec = {"kind": "train", "episodes": self.episodes, "updates": self.updates, "minutes": self.elapsed / 60,
                   "epsilon": eps, "demo_ratio": self.demo_ratio() if self.demos is not None else 0.0, "n_agents": n,
                   "coverage_pct": float(cov.mean()), "return_mean": float(ret.mean()), "loss": float(np.mean(losses)),
                   "round_s": time.time() - t0}
            self.log(rec)
            if self.rounds % 5 == 0 or smoke:
                print(f"ep {self.episodes:6d} | {self.elapsed / 60:5.1f} min | N {n:2d} | eps {eps:.3f} | cov {cov.mean():5.1f} % | "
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
              f"best validation score {self.best:.2f} %", flush=True)
        if smoke:
            print("(smoke run: these figures say nothing about the method; see training/README.md for real runs)", flush=True)


def plot_safely(run_dir: str):
    try:
        from .plot import plot_run
        plot_run(run_dir)
    except Exception as e:  # a plotting problem must not stop training
        print(f"(learning curve not written: {e})", file=sys.stderr)


def run_cli(argv, doc: str, section: str, make):
    """The command line both trainers share: ``make(cfg, seed, run_dir, config_path)`` builds
    the trainer (``load()``, ``train(max_minutes)``); it resumes unless ``--fresh``."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint in --run-dir")
    ap.add_argument("--max-minutes", type=float, default=None, help=f"override [{section}] max_minutes")
    ap.add_argument("--export", default=None, help="export the best checkpoint as a bundle to this directory")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the Rust environments use every core)")
    ap.add_argument("--device", default="auto",
                    help="where the network trains: auto (CUDA when torch sees a GPU, else the CPU), cpu, cuda, cuda:N")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override one config value (a TOML value), e.g. --set imitation.max_rounds=480; "
                         "repeatable; the checkpoints and the manifest record the config as overridden")
    ap.add_argument("--workers", type=int, default=1,
                    help="rollout workers a round's episodes are split over (environments + acting network); "
                         "the same seed and worker count give the same run locally and on Ray")
    ap.add_argument("--ray", default=None, metavar="ADDRESS",
                    help="run the rollout workers as Ray actors: auto (the cluster `ray start` runs here), "
                         "HOST:PORT, ray://HEAD:10001 (Ray Client) or local (a one-node cluster in this process); "
                         "the learner stays in this process (on --device). Default: no Ray, workers in this process")
    ap.add_argument("--worker-cpus", type=float, default=1.0,
                    help="with --ray: CPUs each worker actor reserves (0.5 fits 4 workers on 2 cores)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        print(f"device: {use_device(args.device)}", flush=True)
    except (ValueError, RuntimeError) as e:
        ap.error(str(e))
    cfg = load_config(args.config)
    for item in args.set:
        try:
            apply_override(cfg, item)
        except ValueError as e:
            ap.error(str(e))
    trainer = make(cfg, args.seed, args.run_dir, args.config)
    if args.ray is not None or args.workers != 1:
        try:
            trainer.use_rollouts(Rollouts(cfg, args.seed, "train" if section == "train" else "imitate", args.workers,
                                          args.ray, args.threads, args.worker_cpus, str(device())))
        except ValueError as e:
            ap.error(str(e))
    if not args.fresh and os.path.exists(os.path.join(args.run_dir, "ckpt.pt")):
        trainer.load()
    trainer.train(args.max_minutes)
    if args.export:
        from .export import export_bundle
        export_bundle(os.path.join(args.run_dir, "best.pt"), args.export, run_dir=args.run_dir, config_path=args.config)


def main(argv=None):
    run_cli(argv, __doc__, "train", Trainer)


if __name__ == "__main__":
    main()

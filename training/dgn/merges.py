"""Where a checkpoint's swarm merges: the figures of training/README.md "What limits 3 agents".

    python -m dgn.merges RUN/best.pt [--sizes 3 5] [--seed 1000] [--scenarios 100] [--tiebreaks runtime|ascending|random]
                         [--co-located-within W]
    python -m dgn.merges --teacher [--sizes 3 5 10 30]

For a checkpoint: greedy episodes on the validation scenarios (scenario i = derive_seed(seed,
i, 0)), the mean coverage, how many episodes ever had two agents at one point, and the mean
coverage of those and of the others; when the first meeting happens, how long agents stay at one
point, and how often the network gives two agents at one point the same action (v3 tells them
apart by their tie-breaks, ``--tiebreaks`` which ones). ``--co-located-within W`` plays the
runtime's co-located rank selection (crates/dgn-runtime ``select``: an agent with ``r`` agents
within ``W`` before it in tie-break order takes its ``r``-th best action), as a bundle exported
with ``dgn.export --co-located-within W`` flies. With ``--teacher``: the relay heuristic's coverage with
and without ``dgn.imitate.separated`` labels, and the env-steps with two agents at one point.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

import bridging_py as bp

from .episodes import co_located_ranks, greedy_actions, separated, within  # noqa: F401 (dgn.merges' names)
from .model import model_of
from .train import to_t


def at_one_point(xy: np.ndarray) -> np.ndarray:
    """``[E,N,N]``: the agent pairs ``i < j`` that share a position (``xy [E,N,2]``)."""
    n = xy.shape[1]
    return within(xy, 1e-6) & np.triu(np.ones((n, n), bool), 1)[None]


def co_located(xy: np.ndarray) -> np.ndarray:
    """``[E]``: some two agents share a position."""
    return at_one_point(xy).any((1, 2))


def run(n: int, seed: int, scenarios: int, act, observation: str = "v2"):
    """Plays the scenarios with ``act(obs) -> actions``. Per episode: coverage %, ever merged,
    the decision after which two agents first shared a point (-1: never) and how many
    decisions ended with two at one point; and those decisions summed over all episodes."""
    env = bp.VecEnv(scenarios, n_agents=n, neighborhood_size=8, observation=observation)
    obs = env.reset([bp.derive_seed(seed, i, 0) for i in range(scenarios)])
    linked, merged, merged_steps = np.zeros(scenarios), np.zeros(scenarios, bool), 0
    first, per_episode = np.full(scenarios, -1), np.zeros(scenarios, int)
    for t in range(env.episode_steps):
        r = env.step(act(env, obs))
        obs, linked = r.obs, linked + r.linked
        m = co_located(obs.features[:, :n, 2:4])
        first[m & ~merged] = t + 1
        merged |= m
        merged_steps += int(m.sum())
        per_episode += m
    return linked / env.episode_steps * 100.0, merged, merged_steps, first, per_episode


def load_checkpoint(path: str):
    """The network of a ``dgn.train``/``dgn.imitate`` checkpoint, in eval mode, and its
    observation layout."""
    ck = torch.load(path, weights_only=False, map_location="cpu")
    model = model_of(ck["cfg"], 3)
    model.load_state_dict(ck["online"])
    model.eval()
    return model, ck["cfg"]["task"].get("observation", "v1")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", nargs="?")
    ap.add_argument("--teacher", action="store_true")
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 5])
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--tiebreaks", choices=["runtime", "ascending", "random"], default="runtime",
                    help="v3: the agents' tie-breaks: the runtime's (a hash of the node index), or drawn per "
                         "episode, ascending in agent index as in training, or in random order")
    ap.add_argument("--co-located-within", type=float, default=None, metavar="W",
                    help="the runtime's co-located rank selection within W map units instead of the argmax")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.teacher:
        for n in args.sizes:
            for sep in (False, True):
                def act(env, obs):
                    a = env.heuristic_actions()
                    return separated(obs.features[:, :n, 2:4], a, obs.active, env.step_size) if sep else a
                cov, _, steps, _, _ = run(n, args.seed, args.scenarios, act)
                print(f"{n} agents, {'separated' if sep else 'heuristic'}: coverage {cov.mean():.2f} %, "
                      f"env-steps with two agents at one point: {steps}")
        return
    if not args.checkpoint:
        ap.error("a checkpoint, or --teacher")
    model, observation = load_checkpoint(args.checkpoint)
    rng = np.random.default_rng(0)
    for n in args.sizes:
        state = [model.initial_state(args.scenarios * n)]
        pairs = [0, 0]  # co-located agent pairs at a decision, of them given one action
        tb = {"ascending": np.sort(rng.random((args.scenarios, n)), 1), "random": rng.random((args.scenarios, n))}.get(args.tiebreaks)

        @torch.no_grad()
        def act(env, obs):
            f = obs.features
            if tb is not None:
                f = f.copy()
                f[:, :n, 1] = tb
            q, state[0] = model.act_step(*to_t(f, obs.neighbors, obs.mask), state[0])
            a = greedy_actions(q, f, args.co_located_within)
            at_one = at_one_point(obs.features[:, :n, 2:4])
            pairs[0] += int(at_one.sum())
            pairs[1] += int((at_one & (a[:, :, None] == a[:, None, :])).sum())
            return a
        cov, merged, _, first, per_episode = run(n, args.seed, args.scenarios, act, observation)
        print(f"{n} agents: coverage {cov.mean():.2f} %; episodes with two agents at one point: {merged.sum()} "
              f"(their coverage {cov[merged].mean() if merged.any() else float('nan'):.1f} %, the others' "
              f"{cov[~merged].mean():.1f} %); below 50 %: {(cov < 50).sum()}")
        if merged.any():
            print(f"  first meeting at decision {np.median(first[merged]):.0f} (median; max "
                  f"{first[merged].max()}), decisions spent at one point {np.median(per_episode[merged]):.0f} "
                  f"(median; max {per_episode[merged].max()}); of {pairs[0]} decisions of two agents at one point, "
                  f"{pairs[1]} gave both the same action")


if __name__ == "__main__":
    main()

"""A stronger centralized teacher for small swarms: the relay heuristic with a one-step lookahead.

The task model scores a decision after the agents move *and the targets take their step*
(``bridging::env::Env::step``). The relay heuristic (``RelayHeuristic``) places the agents on
slots computed for where the targets are now, so a target's step can break a chain the
heuristic just formed. This teacher reads the same global state and the walk's rule (the
paper's random walk: T1, then T2, each takes one of its legal moves, uniformly), and among
all joint actions of the swarm takes the one that maximizes the probability that the targets
are linked after this step, exactly, over every legal target move:

- where the heuristic's joint action is certain to link, or nothing beats it, it is kept;
- otherwise the best joint action is taken, ties broken by the smallest total distance
  between where it and the heuristic's joint action put the agents;
- joint actions that land two agents on one point are never taken (the one-hop student
  cannot tell co-located agents apart; ``dgn.imitate.separated`` does the same to labels).

The search is over ``9^N`` joint actions, so it runs for ``N <= max_agents`` (3 by default:
729 joint actions against up to 64 target moves) and for the paper's random walk of two
targets; elsewhere, and for a swarm with an inactive agent, the heuristic's actions are
returned unchanged. On the 100 protocol scenarios of seed 10000 at 3 agents it covers 92.91 %
against the heuristic's 92.50 and the oracle bound's 93.05 (training/README, "A teacher that
looks one step ahead"). ``[imitation] teacher = "lookahead"`` labels ``dgn.imitate``'s
episodes with it.
"""

from __future__ import annotations

import itertools

import numpy as np

N_ACTIONS = 9
# ``[imitation] teacher``: the relay heuristic (the default) or this module's lookahead.
TEACHERS = ("relay", "lookahead")


def teaches(im: dict | None) -> bool:
    """Whether ``[imitation]`` (None: no imitation) labels with the lookahead; any other
    ``teacher`` than :data:`TEACHERS` is refused."""
    name = (im or {}).get("teacher", TEACHERS[0])
    if name not in TEACHERS:
        raise ValueError(f"[imitation] teacher = {name!r}: one of {', '.join(repr(t) for t in TEACHERS)}")
    return name == TEACHERS[1]


class Lookahead:
    """The one-step lookahead teacher for a task (``bridging_py.VecEnv.config``, the
    ``bridging::TaskConfig`` serde form)."""

    MAX_AGENTS = 3

    def __init__(self, cfg: dict, max_agents: int = MAX_AGENTS):
        self.range = float(cfg["comm_range"])
        self.step = float(cfg["step"])
        self.min_sep, self.max_sep = float(cfg["target_min_sep"]), float(cfg["target_max_sep"])
        motion = cfg.get("target_motion")
        kind = motion.get("kind") if isinstance(motion, dict) else motion
        self.applies = kind == "random-walk" and int(cfg.get("target_count", 2)) == 2
        self.max_agents = max_agents
        normalized = str(cfg.get("diagonal", "")).lower() == "normalized"
        self.moves = np.array([self.displacement(a, normalized) for a in range(N_ACTIONS)])
        self.target_moves = np.array([self.moves[a] for a in range(N_ACTIONS) if a != 4])
        self.joint = {}

    def displacement(self, action: int, normalized: bool) -> np.ndarray:
        dx, dy = action // 3 - 1, action % 3 - 1
        d = np.array([dx, dy], np.float64) * self.step
        return d / np.sqrt(2.0) if normalized and dx and dy else d

    def target_outcomes(self, t1: np.ndarray, t2: np.ndarray):
        """Every (T1', T2', probability) of the walk's next step (``bridging::targets``)."""
        def legal(me, other):
            ps = me[None] + self.target_moves
            d = np.linalg.norm(ps - other[None], axis=1)
            ok = (ps >= 0).all(1) & (ps <= 1).all(1) & (d >= self.min_sep) & (d <= self.max_sep)
            return ps[ok] if ok.any() else me[None]
        a_s, b_s, w = [], [], []
        l1 = legal(t1, t2)
        for a in l1:
            l2 = legal(t2, a)
            a_s.append(np.repeat(a[None], len(l2), 0))
            b_s.append(l2)
            w.append(np.full(len(l2), 1.0 / len(l1) / len(l2)))
        return np.concatenate(a_s), np.concatenate(b_s), np.concatenate(w)

    def linked_probability(self, agents: np.ndarray, t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
        """``agents [J, N, 2]`` (each row a placement after the move) -> P(T1 and T2 linked) ``[J]``
        after the targets' step."""
        a, b, w = self.target_outcomes(t1, t2)
        j, n, _ = agents.shape
        o = len(w)
        nodes = np.empty((j, o, n + 2, 2))
        nodes[:, :, 0], nodes[:, :, -1], nodes[:, :, 1:-1] = a[None], b[None], agents[:, None]
        adj = np.linalg.norm(nodes[:, :, :, None] - nodes[:, :, None, :], axis=-1) <= self.range
        reach = adj[:, :, 0]
        for _ in range(n):
            reach = reach | (reach[:, :, :, None] & adj).any(2)
        return (reach[:, :, -1] * w[None]).sum(1)

    def joint_actions(self, n: int) -> np.ndarray:
        if n not in self.joint:
            self.joint[n] = np.array(list(itertools.product(range(N_ACTIONS), repeat=n)), np.int64)
        return self.joint[n]

    def one(self, agents: np.ndarray, targets: np.ndarray, heuristic: np.ndarray) -> np.ndarray:
        """The teacher's joint action for one environment (``agents [N, 2]``, ``targets [2, 2]``,
        the heuristic's ``[N]``)."""
        n = len(agents)
        joint = self.joint_actions(n)
        h = int(np.ravel_multi_index(tuple(int(x) for x in heuristic), (N_ACTIONS,) * n))
        placed = np.clip(agents[None] + self.moves[joint], 0.0, 1.0)
        t1, t2 = targets[0], targets[1]
        if self.linked_probability(placed[h:h + 1], t1, t2)[0] >= 1.0 - 1e-9:
            return heuristic
        p = self.linked_probability(placed, t1, t2)
        apart = np.ones(len(joint), bool)
        for i, k in itertools.combinations(range(n), 2):
            apart &= np.abs(placed[:, i] - placed[:, k]).max(1) > 1e-9
        ok = np.where(apart, p, -1.0)
        best = ok.max()
        if best <= p[h] + 1e-9:
            return heuristic
        cand = np.nonzero(ok >= best - 1e-9)[0]
        dist = np.linalg.norm(placed[cand] - placed[h][None], axis=-1).sum(1)
        return joint[cand[int(dist.argmin())]].astype(heuristic.dtype)

    def coordinate(self, agents: np.ndarray, targets: np.ndarray, heuristic: np.ndarray, passes: int = 2) -> np.ndarray:
        """The same objective by coordinate ascent, for any swarm size: from the heuristic's
        joint action, each agent in turn takes the action (the others' held) that most raises
        the probability of staying linked, never landing on another agent; at most ``passes``
        rounds over the agents, fewer when a round changes nothing. ``9 N`` placements a round
        instead of ``9^N``; at 3 agents it covers what the joint search covers
        (training/README, "A teacher that looks one step ahead")."""
        n = len(agents)
        t1, t2 = targets[0], targets[1]
        a = np.asarray(heuristic, np.int64).copy()
        p = self.linked_probability(np.clip(agents + self.moves[a], 0.0, 1.0)[None], t1, t2)[0]
        for _ in range(passes if p < 1.0 - 1e-9 else 0):
            improved = False
            for i in range(n):
                cands = np.repeat(a[None], N_ACTIONS, 0)
                cands[:, i] = np.arange(N_ACTIONS)
                placed = np.clip(agents[None] + self.moves[cands], 0.0, 1.0)
                pc = self.linked_probability(placed, t1, t2)
                for k in np.argsort(-pc, kind="stable"):
                    if pc[k] <= p + 1e-9:
                        break
                    others = np.delete(placed[k], i, 0)
                    if (np.abs(others - placed[k][i]).max(1) > 1e-9).all():
                        a, p, improved = cands[k], pc[k], True
                        break
            if not improved:
                break
        return a.astype(np.asarray(heuristic).dtype)

    def actions(self, env, heuristic: np.ndarray, active: np.ndarray, search: str = "joint") -> np.ndarray:
        """The teacher's actions ``[E, N]`` for every environment of a ``bridging_py.VecEnv``,
        given the heuristic's ``[E, N]`` and which agents are active ``[E, N]``; ``search``:
        ``"joint"`` (:meth:`one`, up to ``max_agents``) or ``"coordinate"`` (:meth:`coordinate`,
        any size). The heuristic's actions are kept for an environment with an inactive agent,
        and wherever the lookahead does not apply."""
        if search not in ("joint", "coordinate"):
            raise ValueError(f"search {search!r}: \"joint\" or \"coordinate\"")
        decide = self.one if search == "joint" else self.coordinate
        if not self.applies or (search == "joint" and heuristic.shape[1] > self.max_agents):
            return heuristic
        out = heuristic.copy()
        for e in range(heuristic.shape[0]):
            if not np.asarray(active[e]).all():
                continue
            agents, targets, _t = env.positions(e)
            if len(targets) != 2:
                continue
            out[e] = decide(np.asarray(agents, np.float64), np.asarray(targets, np.float64), heuristic[e])
        return out


def coverage(seed: int, scenarios: int, n: int, lookahead: bool, search: str = "joint") -> np.ndarray:
    """Coverage % per scenario of the relay heuristic, or of this teacher (``search`` as in
    :meth:`Lookahead.actions`), on the evaluation protocol's scenarios of ``seed``
    (``bridging_py.derive_seed(seed, i, 0)``, as ``swarmctl eval``). Its own episode loop:
    ``dgn.merges.run`` plays the same, but importing it here would close an import cycle
    (merges -> train -> rollout -> lookahead)."""
    import bridging_py as bp
    env = bp.VecEnv(scenarios, n_agents=n, neighborhood_size=8, observation="v3")
    obs = env.reset([bp.derive_seed(seed, i, 0) for i in range(scenarios)])
    teacher = Lookahead(env.config) if lookahead else None
    linked = np.zeros(scenarios)
    for _ in range(env.episode_steps):
        a = np.asarray(env.heuristic_actions())
        if teacher is not None:
            a = teacher.actions(env, a, np.asarray(obs.active, bool), search)
        r = env.step(a)
        obs, linked = r.obs, linked + np.asarray(r.linked)
    return linked / env.episode_steps * 100.0


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(description="The relay heuristic against its one-step lookahead on the protocol's scenarios.")
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--search", choices=["joint", "coordinate"], default="joint",
                    help="joint: every joint action (the teacher of dgn.imitate, up to 3 agents); coordinate: "
                         "coordinate ascent from the heuristic's, at any size")
    args = ap.parse_args(argv)
    h = coverage(args.seed, args.scenarios, args.agents, False)
    look = coverage(args.seed, args.scenarios, args.agents, True, args.search)
    d = look - h
    print(f"{args.agents} agents, {args.scenarios} scenarios of seed {args.seed}: relay heuristic {h.mean():.2f} %, "
          f"lookahead ({args.search}) {look.mean():.2f} % (paired {d.mean():+.2f} +- {1.96 * d.std(ddof=1) / np.sqrt(len(d)):.2f}; "
          f"lower in {int((d < 0).sum())}, higher in {int((d > 0).sum())})", flush=True)


if __name__ == "__main__":
    main()

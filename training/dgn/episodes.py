"""What a round plays, shared by the learner (``dgn.train``, ``dgn.imitate``) and the rollout
workers (``dgn.rollout``): the episodes' domain randomization (:class:`Randomizer`), the
episode loop (:func:`run_episodes`), the heuristic's actions with no two agents on one point
(:func:`separated`), the greedy action the deployed runtime takes, argmax or co-located rank
(:func:`greedy_actions`), and the observation batch onto a worker's device (:func:`to_t_on`). It
imports neither the trainers nor the workers, so they can import it without a cycle.
"""

from __future__ import annotations

import numpy as np
import torch

import bridging_py as bp

from .model import N_ACTIONS, mask_code


def within(xy: np.ndarray, d: float) -> np.ndarray:
    """``[..., N, N]``: the agent pairs less than ``d`` apart (Chebyshev; ``xy [..., N, 2]``)."""
    return np.abs(xy[..., :, None, :] - xy[..., None, :, :]).max(-1) < d


def co_located_ranks(xy: np.ndarray, tiebreaks: np.ndarray, d: float) -> np.ndarray:
    """``[E,N]``: how many agents within ``d`` (Chebyshev) of each agent come before it in
    tie-break order (``xy [E,N,2]``, ``tiebreaks [E,N]``): the runtime's co-located rank. All
    agents count, where the runtime counts those of the bounded neighborhood: the same while
    fewer than K agents share a point."""
    before = tiebreaks[:, None, :] < tiebreaks[:, :, None]
    return (within(xy, d) & before).sum(-1)


def greedy_actions(q: torch.Tensor, feats: np.ndarray, within_d: float | None) -> np.ndarray:
    """The action each agent's runtime takes from its scores ``q [E,N,9]``: the argmax, or with
    ``within_d`` the co-located rank selection (crates/dgn-runtime ``select``, a bundle's
    ``action_selection``): an agent with ``r`` agents within ``within_d`` of it that come before
    it in tie-break order takes its ``r``-th best action. ``feats [E,V,9]``: the observation
    the network read (agents' tie-breaks in column 1, observed positions in columns 2-3, v3)."""
    if within_d is None:
        return q.argmax(-1).cpu().numpy()
    n = q.shape[1]
    order = torch.sort(q, dim=-1, descending=True, stable=True).indices.cpu().numpy()
    r = co_located_ranks(np.asarray(feats[:, :n, 2:4]), np.asarray(feats[:, :n, 1]), within_d)
    return np.take_along_axis(order, np.minimum(r, order.shape[-1] - 1)[..., None], -1)[..., 0]


def co_located_within(cfg: dict | None) -> float | None:
    """``[model] co_located_within``: the co-located rank selection the run acts, validates and
    exports with (None: the argmax). Observation v3 only (it reads the tie-breaks)."""
    w = ((cfg or {}).get("model") or {}).get("co_located_within")
    if w is None:
        return None
    if (cfg.get("task") or {}).get("observation") != "v3" or not float(w) > 0:
        raise ValueError(f"[model] co_located_within = {w}: a positive distance (map units), with [task] observation = \"v3\"")
    return float(w)


def to_t_on(dev: torch.device, obs_feats, obs_nb, obs_mask):
    """``to_t`` onto a given device (a rollout worker's)."""
    return (torch.from_numpy(np.array(obs_feats)).to(dev), torch.from_numpy(obs_nb.astype(np.int64)).to(dev),
            torch.from_numpy(obs_mask.astype(np.float32)).to(dev))


class Randomizer:
    """Domain randomization of training episodes (``[randomization]``), documented in
    training/README.md. All probabilities are per decision unless said otherwise.

    - ``position_noise``: std (map units; a step is 0.05) of Gaussian noise on every node's
      observed position, as telemetry would have it; the targets' position columns of every
      node carry the same noisy target positions.
    - ``stale_prob``: chance that a node's observed position is the one observed at the
      previous decision (a telemetry message that did not arrive).
    - ``target_drift``: targets are observed up to this fraction of a step off, per axis
      (they keep moving between the observation and the decision).
    - ``dropout_prob`` (per episode and env): one agent leaves the graph (``active`` false:
      no edges, does not move) for ``dropout_steps = [lo, hi]`` decisions, then rejoins.
    - ``shortfall_prob`` (per agent): a moving agent stops short of its waypoint by up to
      ``shortfall_max`` of the step (applied after the step is scored, so it shapes the
      next decision's start).
    - ``member_drop = [lo, hi]`` (the onboard mesh): per episode and env a rate ``r`` drawn
      uniformly in ``[lo, hi]``; per agent, decision and *agent* neighbour (not itself, not a
      target: a target's latent is computed by the deciding agent itself onboard), the
      neighbour's phase-1 message is missed with probability ``r``: it is not in the agent's
      neighbourhood at all (neither in the encoder's slots of the agent's own latent nor in
      its second attention layer; ``src/agent/dgn.rs``, ``Round::latent``); otherwise its
      phase-2 latent is missed with probability ``r``: it stays in the encoder's slots but is
      masked out of the second layer (``dgn::decide``'s ``dropped``). The mask then carries
      code 2 for such a slot (``DGN.step_features``). A target's own neighbourhood (its
      latent) loses agents at the same rate, as the deciding agent builds it from the agents
      it heard. Onboard each round's message goes twice, so 30 % datagram loss misses a
      member with about 0.3^2 = 0.09; ``[0, 0.3]`` covers that and a single copy.
    - with ``message_age = A > 0`` (``[model] message_age``: the network reads each member's
      message age), a member whose phase-1 message was missed but was heard within the last
      ``A`` decisions stays in the agent's neighbourhood with the features it was last heard
      with and its age (decisions since; mask code ``1 + 2 * age + missed``,
      :func:`dgn.model.mask_codes`), as the onboard runtime keeps it; its phase-2 latent is
      then missed with probability ``r``. Misses are counted per observer and member, and a
      pair that is not in the graph is not heard (its count runs on). Targets' own
      neighbourhoods drop missed agents as before.
    - ``target_hold_prob``, ``target_hold_steps = [lo, hi]`` (onboard target beliefs): per
      env, target and decision, while no active agent is within radio range of the target,
      a hold starts with this probability: the target's observed position (the T1/T2 columns
      of every node) stays at the value observed at the previous decision for ``lo..hi``
      decisions, or until an agent comes within range (onboard a belief is refreshed only
      when some agent hears the target's radio).

    The communication graph itself (who is within range, the degree feature) stays the true
    one; ``member_drop`` only masks members out of it.

    With ``tiebreaks`` (observation v3) every episode also draws the agents' tie-breaks
    (column 1) afresh, uniform in [0, 1) and ascending in agent index: the flight runtime's
    values (``bridging::observation::tiebreak``, a hash of the node index) are fixed, and a
    policy must not learn what any one value means, only which neighbor's is lower. Ascending,
    because the centralized heuristic and ``dgn.imitate.separated`` break ties between
    co-located agents by index: the lower tie-break keeps the heuristic's move.
    """

    def __init__(self, spec: dict | None, rng: np.random.Generator, step: float, tiebreaks: bool = False,
                 message_age: int = 0):
        self.s = spec or {}
        self.rng, self.step, self.tiebreaks = rng, step, tiebreaks
        self.max_age = int(message_age)
        scalars = {k: v for k, v in self.s.items() if k not in ("dropout_steps", "member_drop", "target_hold_steps")}
        self.on = any(float(v) > 0 for v in scalars.values())
        md = self.s.get("member_drop", [0.0, 0.0])
        if len(md) != 2 or not 0.0 <= float(md[0]) <= float(md[1]) <= 1.0:
            raise ValueError(f"[randomization] member_drop = {md}: expected [lo, hi] with 0 <= lo <= hi <= 1")
        self.member_drop = (float(md[0]), float(md[1]))
        self.hold_p = float(self.s.get("target_hold_prob", 0.0))
        self.hold_steps = tuple(int(x) for x in self.s.get("target_hold_steps", [5, 40]))
        self.tb = None
        self.drop_rate = None
        self.held_decisions = 0  # decisions x targets held so far (target_hold_*)

    def begin(self, env: bp.VecEnv):
        e, n, steps = env.n_envs, env.n_agents, env.episode_steps
        self.prev_xy = None
        self.range = float(env.comm_range)
        lo, hi = self.member_drop
        self.drop_rate = self.rng.uniform(lo, hi, e) if hi > 0 else None
        self.hold_left = np.zeros((e, 2), np.int64)
        self.hold_xy = np.zeros((e, 2, 2), np.float32)
        self.tb = np.sort(self.rng.random((e, n)), axis=1).astype(np.float32) if self.tiebreaks else None
        v = n + 2
        # message_age: decisions since observer v last heard agent u's phase 1 (A + 1: never).
        self.miss = np.full((e, v, v), self.max_age + 1, np.int64) if self.max_age else None
        self.hist = []  # the features of the previous decisions, newest first (message_age)
        self.past = None
        self.drop = []  # (env, agent, start, end)
        p = float(self.s.get("dropout_prob", 0.0))
        lo, hi = self.s.get("dropout_steps", [5, 25])
        for i in range(e):
            if n >= 2 and self.rng.random() < p:
                start = int(self.rng.integers(0, max(1, steps - lo)))
                self.drop.append((i, int(self.rng.integers(n)), start, start + int(self.rng.integers(lo, hi + 1))))

    def before_decision(self, env: bp.VecEnv, t: int) -> bool:
        """Toggles dropped agents; True when the observation must be taken again."""
        changed = False
        for i, a, start, end in self.drop:
            if t == start:
                env.set_active(i, a, False)
                changed = True
            elif t == end:
                env.set_active(i, a, True)
                changed = True
        return changed

    def mask(self, obs) -> np.ndarray:
        """The neighbourhood masks the network sees (``member_drop``): ``obs.mask`` itself
        when off, else uint8 codes, 0 = not a member, 1 = member, 2 = in the encoder's slots
        but its latent missed (masked out of the second attention layer)."""
        if self.drop_rate is None:
            return obs.mask
        m = np.asarray(obs.mask).astype(np.uint8)
        nb = np.asarray(obs.neighbors)
        e, v, k = m.shape
        n = v - 2
        r = self.drop_rate[:, None, None]
        agent_member = (m > 0) & (nb < n)
        agent_member[:, :, 0] = False  # itself
        u = self.rng.random((e, v, k))
        phase1 = agent_member & (u < r)
        if self.miss is not None:
            return self.aged(m, nb, agent_member, phase1, r, n)
        m[phase1] = 0
        # Phase 2 (agents' rows only): a latent missed after its phase 1 was heard.
        phase2 = agent_member & ~phase1 & (u < r + (1.0 - r) * r)
        phase2[:, n:] = False
        m[phase2] = 2
        return m

    def aged(self, m, nb, agent_member, phase1, r, n):
        """:meth:`mask` with message ages (``message_age``)."""
        e, v, k = m.shape
        ei = np.arange(e)[:, None, None]
        vi = np.arange(v)[None, :, None]
        nbl = nb.astype(np.int64)
        before = self.miss[ei, vi, nbl]
        self.miss += 1
        np.minimum(self.miss, self.max_age + 1, out=self.miss)
        heard = agent_member & ~phase1
        ee, vv, kk = np.nonzero(heard)
        self.miss[ee, vv, nbl[ee, vv, kk]] = 0
        age = np.where(phase1, np.minimum(before + 1, self.max_age + 1), 0)
        stale = phase1 & (age <= self.max_age)
        stale[:, n:] = False  # a target's neighbourhood: the agents heard this decision
        gone = phase1 & ~stale
        missed2 = agent_member & ~gone & (self.rng.random((e, v, k)) < r)
        missed2[:, n:] = False
        return mask_code((m > 0) & ~gone, missed2, np.where(stale, age, 0)).astype(np.uint8)

    def features(self, feats: np.ndarray) -> np.ndarray:
        f = self.randomized(feats)
        if self.max_age:
            # What ``past`` gives the acting network: the previous decisions' features.
            self.past = np.stack(self.hist, 1) if self.hist else None
            self.hist = ([np.array(f, copy=True)] + self.hist)[:self.max_age]
        return f

    def past_on(self, dev: torch.device):
        """``past`` for :meth:`dgn.model.DGN.act_step` on ``dev`` (None without message ages)."""
        return None if self.past is None else torch.from_numpy(self.past).to(dev)

    def randomized(self, feats: np.ndarray) -> np.ndarray:
        hold = self.hold_p > 0
        if not self.on and self.tb is None and not hold:
            return feats
        f = np.array(feats, copy=True)
        if self.tb is not None:
            f[:, :self.tb.shape[1], 1] = self.tb
        if not self.on and not hold:
            return f
        e, v = f.shape[:2]
        true_xy = np.array(f[:, :, 2:4], copy=True)
        xy = f[:, :, 2:4]
        sigma = float(self.s.get("position_noise", 0.0))
        if sigma > 0:
            xy += self.rng.normal(0.0, sigma, xy.shape).astype(np.float32)
        d = float(self.s.get("target_drift", 0.0)) * self.step
        if d > 0:
            xy[:, v - 2:] += self.rng.uniform(-d, d, (e, 2, 2)).astype(np.float32)
        ps = float(self.s.get("stale_prob", 0.0))
        if ps > 0 and self.prev_xy is not None:
            stale = self.rng.random((e, v)) < ps
            xy[stale] = self.prev_xy[stale]
        np.clip(xy, 0.0, 1.0, out=xy)
        f[:, :, 2:4] = xy
        f[:, :, 5:7] = xy[:, v - 2:v - 1, :]
        f[:, :, 7:9] = xy[:, v - 1:v, :]
        if hold:
            self.hold_targets(f, true_xy, xy)
        self.prev_xy = xy.copy()
        return f

    def hold_targets(self, f: np.ndarray, true_xy: np.ndarray, xy: np.ndarray):
        """``target_hold_*``: the T1/T2 columns (5-8) of held targets at their held value."""
        e, v = f.shape[:2]
        n = v - 2
        agents = true_xy[:, :n, None, :]  # [E,N,1,2]
        targets = true_xy[:, None, n:, :]  # [E,1,2,2]
        dist = np.linalg.norm(agents - targets, axis=-1)  # [E,N,2]
        # Inactive agents (dropout) sit where they left; they are not excluded here (a small
        # overestimate of who hears a target).
        heard = (dist <= self.range + 1e-9).any(1)  # [E,2]
        self.hold_left[heard] = 0
        prev = self.prev_xy[:, n:, :] if self.prev_xy is not None else xy[:, n:, :]
        start = ~heard & (self.hold_left == 0) & (self.rng.random((e, 2)) < self.hold_p)
        lo, hi = self.hold_steps
        if start.any():
            self.hold_left[start] = self.rng.integers(lo, hi + 1, int(start.sum()))
            self.hold_xy[start] = prev[start]
        held = self.hold_left > 0
        if held.any():
            for j in range(2):
                rows = held[:, j]
                f[rows, :, 5 + 2 * j:7 + 2 * j] = self.hold_xy[rows, j][:, None, :]
            self.hold_left[held] -= 1
        self.held_decisions += int(held.sum())

    def after_step(self, env: bp.VecEnv, before: np.ndarray, obs) -> object:
        """Waypoint shortfall; returns the observation to continue from."""
        p = float(self.s.get("shortfall_prob", 0.0))
        if p <= 0:
            return obs
        n = env.n_agents
        after = obs.features[:, :n, 2:4]
        moved = np.abs(after - before).sum(-1) > 1e-9
        pick = (self.rng.random(moved.shape) < p) & moved & obs.active
        if not pick.any():
            return obs
        frac = self.rng.uniform(0.0, float(self.s.get("shortfall_max", 0.5)), moved.shape)
        for i, a in zip(*np.nonzero(pick)):
            x, y = after[i, a] - frac[i, a] * (after[i, a] - before[i, a])
            env.set_agent_position(int(i), int(a), float(x), float(y))
        return env.observe()


class _Seen:
    """An observation with the randomized masks (``Randomizer.mask``) in place of the true
    ones; every other attribute is the observation's."""

    def __init__(self, obs, mask):
        self._obs, self.mask = obs, mask

    def __getattr__(self, name):
        return getattr(self._obs, name)


def run_episodes(env: bp.VecEnv, seeds, policy, scale: float, rand: Randomizer | None = None):
    """Plays one episode in each env; ``policy(obs, feats, t) -> actions [E,N]`` (``feats``:
    the randomized features the policy sees). Returns the arrays the replay stores plus the
    unscaled return and coverage per episode."""
    e, steps = env.n_envs, env.episode_steps
    v, k, n = env.n_nodes, env.neighborhood_size, env.n_agents
    feats = np.zeros((e, steps, v, 9), np.float32)
    nbrs = np.zeros((e, steps, v, k), np.int8)
    mask = np.zeros((e, steps, v, k), np.uint8)  # 0/1, or Randomizer.mask's codes
    acts = np.zeros((e, steps, n), np.int8)
    rew = np.zeros((e, steps), np.float32)
    linked = np.zeros((e, steps), bool)
    active = np.ones((e, steps, n), bool)
    obs = env.reset(seeds)
    if rand is not None:
        rand.begin(env)
    for t in range(steps):
        if rand is not None and rand.before_decision(env, t):
            obs = env.observe()
        f = rand.features(obs.features) if rand is not None else obs.features
        m = rand.mask(obs) if rand is not None else obs.mask
        feats[:, t], nbrs[:, t], mask[:, t], active[:, t] = f, obs.neighbors, m, obs.active
        a = policy(obs if m is obs.mask else _Seen(obs, m), f, t)
        before = obs.features[:, :n, 2:4].copy()
        r = env.step(a)
        acts[:, t], rew[:, t], linked[:, t] = a, r.reward * scale, r.linked
        obs = rand.after_step(env, before, r.obs) if rand is not None else r.obs
    # Rejoin every dropped agent, so the next reset starts clean (reset does it anyway).
    return (feats, nbrs, mask, acts, rew, linked, active), rew.sum(1) / scale, linked.mean(1) * 100.0


def separated(xy: np.ndarray, actions: np.ndarray, active: np.ndarray, step: float) -> np.ndarray:
    """The heuristic's actions with no two agents landing on one point.

    ``xy [E,N,2]`` true positions, ``actions [E,N]`` (index ``3*ix + iy``, per-axis moves of
    ``step``, clamped to the map), ``active [E,N]``. The centralized heuristic lets agents
    pass through each other's positions (it tells co-located agents apart by index); agents
    deciding from one-hop observations cannot: two agents at one point see exactly the same
    thing from then on. So, in index order, an agent whose move would land where an earlier
    agent lands takes instead the free move that lands closest to where it was heading (the
    label stays the heuristic's wherever no two agents would meet).
    """
    e, n = actions.shape
    signs = np.array([[i // 3 - 1, i % 3 - 1] for i in range(N_ACTIONS)], np.float64)  # [9,2]
    start = xy.astype(np.float64)
    cand = np.clip(start[:, :, None, :] + signs[None, None] * step, 0.0, 1.0)  # [E,N,9,2]
    out = np.asarray(actions, np.int64).copy()
    land = np.take_along_axis(cand, out[:, :, None, None].repeat(2, -1), axis=2)[:, :, 0]  # [E,N,2]
    eps = 1e-6
    for j in range(1, n):
        earlier = land[:, :j]  # [E,j,2]
        live = active[:, :j] & active[:, j:j + 1]  # [E,j]
        hit = ((np.abs(earlier - land[:, j:j + 1]).max(-1) < eps) & live).any(1)  # [E]
        if not hit.any():
            continue
        idx = np.nonzero(hit)[0]
        c = cand[idx, j]  # [h,9,2]
        taken = ((np.abs(c[:, :, None, :] - earlier[idx][:, None, :, :]).max(-1) < eps) & live[idx][:, None, :]).any(-1)
        dist = np.linalg.norm(c - land[idx, j][:, None, :], axis=-1) + np.where(taken, 1e9, 0.0)
        best = dist.argmin(-1)
        out[idx, j] = best
        land[idx, j] = c[np.arange(len(idx)), best]
    return out

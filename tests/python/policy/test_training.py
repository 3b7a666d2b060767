"""The DGN model: batched training forward equals the per-node export path."""

import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "../../../training"))

import bridging_py as bp  # noqa: E402
from dgn.model import DGN, normalization_for  # noqa: E402
from dgn.train import to_t  # noqa: E402


def test_batched_forward_equals_per_node_calls_with_zero_padding():
    torch.manual_seed(0)
    m = DGN(3, 16, 2, 16).eval()
    v = bp.VecEnv(1)
    obs = v.reset([5])
    for _ in range(20):
        obs = v.step(np.array([[8, 5, 2]])).obs
    offset, scale = (np.array(x, np.float32) for x in normalization_for(3))
    state = m.initial_state(3)
    with torch.no_grad():
        q_batched, _ = m.act_step(*to_t(obs.features, obs.neighbors, obs.mask), state)
        lat = []
        for node in range(5):
            mk = obs.mask[0, node].astype(np.float32)
            raw = obs.features[0][obs.neighbors[0, node]] * mk[:, None]
            norm = (raw - offset) * scale * mk[:, None]
            lat.append(m.encoder.forward_normalized(torch.from_numpy(norm[None]), torch.from_numpy(mk[None]))[0].numpy())
        for i in range(3):
            mk = obs.mask[0, i].astype(np.float32)
            L = np.stack([lat[u] for u in obs.neighbors[0, i]]) * mk[:, None]
            q, _, _ = m.agent(torch.from_numpy(L[None]), torch.from_numpy(mk[None]), state[0][i:i + 1], state[1][i:i + 1])
            np.testing.assert_allclose(q[0].numpy(), q_batched[0, i].numpy(), atol=1e-5)


def test_unroll_equals_stepping_the_cell():
    torch.manual_seed(1)
    m = DGN(3, 16, 2, 16).eval()
    v = bp.VecEnv(2)
    obs = v.reset([1, 2])
    fs, nbs, mks = [], [], []
    for t in range(6):
        fs.append(obs.features.copy()); nbs.append(obs.neighbors.copy()); mks.append(obs.mask.copy())
        obs = v.step(np.full((2, 3), t % 9)).obs
    f, nb, mk = np.stack(fs, 1), np.stack(nbs, 1), np.stack(mks, 1)
    with torch.no_grad():
        q_seq, _ = m.unroll(torch.from_numpy(f), torch.from_numpy(nb.astype(np.int64)), torch.from_numpy(mk.astype(np.float32)))
        state = m.initial_state(6)
        for t in range(6):
            q, state = m.act_step(*to_t(f[:, t], nb[:, t], mk[:, t]), state)
            np.testing.assert_allclose(q.numpy(), q_seq[:, t].numpy(), atol=1e-5)


# ---- size-free observation (v2), several swarm sizes, domain randomization --------------

from dgn.train import Randomizer, run_episodes, td_loss  # noqa: E402


def test_v2_column_1_is_the_capped_degree_and_normalization_ignores_the_size():
    for n in (3, 12, 40):
        v = bp.VecEnv(2, n_agents=n, neighborhood_size=8, observation="v2")
        obs = v.reset([1, 2])
        deg = np.minimum(obs.adjacency.sum(-1), bp.DEGREE_CAP)
        np.testing.assert_array_equal(obs.features[:, :, 1], deg)
    assert normalization_for(3, "v2") == normalization_for(30, "v2")
    assert normalization_for(3, "v1") != normalization_for(30, "v1")


def test_one_model_runs_every_swarm_size():
    torch.manual_seed(0)
    m = DGN(3, 16, 2, 16, observation="v2").eval()
    for n in (3, 7, 12):
        v = bp.VecEnv(2, n_agents=n, neighborhood_size=8, observation="v2")
        obs = v.reset([3, 4])
        with torch.no_grad():
            q, _ = m.act_step(*to_t(obs.features, obs.neighbors, obs.mask), m.initial_state(2 * n))
        assert q.shape == (2, n, 9)


def test_randomization_perturbs_positions_drops_agents_and_stops_short():
    spec = {"position_noise": 0.01, "stale_prob": 0.2, "target_drift": 0.5, "dropout_prob": 1.0,
            "dropout_steps": [5, 10], "shortfall_prob": 1.0, "shortfall_max": 0.5}
    rng = np.random.default_rng(0)
    v = bp.VecEnv(4, n_agents=5, neighborhood_size=8, observation="v2")
    rand = Randomizer(spec, rng, v.step_size)
    seen = []

    def policy(obs, f, t):
        seen.append((obs.features.copy(), f.copy()))
        return np.full((4, 5), 8)  # diagonal forward: every agent moves

    data, _, _ = run_episodes(v, [1, 2, 3, 4], policy, 0.01, rand)
    feats, nbrs, mask, acts, rew, linked, active = data
    true, noisy = seen[10]
    assert np.abs(noisy[:, :, 2:4] - true[:, :, 2:4]).max() > 0
    np.testing.assert_array_equal(noisy[:, :, [0, 1, 4]], true[:, :, [0, 1, 4]])
    # The targets' columns carry the observed (noisy) target positions.
    np.testing.assert_array_equal(noisy[:, 0, 5:7], noisy[:, -2, 2:4])
    # Every env lost one agent for 5-10 decisions, then got it back.
    out = (~active).sum(1)  # [E, N] decisions out
    assert ((out > 0).sum(1) == 1).all() and (out.max(1) >= 5).all() and (out.max(1) <= 10).all()
    assert active[:, -1].all() or (out.sum(1) > 0).all()
    # Shortfall: some moves covered less than a full step (per axis 0.05).
    moved = np.abs(np.diff(np.stack([s[0][:, :5, 2] for s in seen], 1), axis=1))
    assert (moved[moved > 0] < 0.05 - 1e-6).any()


def test_member_drop_masks_agent_neighbours_as_the_onboard_mesh_does():
    """member_drop: agent members (never self, never a target) missing from an agent's
    neighbourhood (code 0: phase 1 missed) or only from its second layer (code 2: the latent
    missed); targets' rows lose agents, never code 2; the network sees exactly these masks."""
    rng = np.random.default_rng(3)
    v = bp.VecEnv(4, n_agents=6, neighborhood_size=8, observation="v3")
    rand = Randomizer({"member_drop": [0.3, 0.3]}, rng, v.step_size, tiebreaks=True)
    seen = []

    def policy(obs, f, t):
        seen.append(np.asarray(obs.mask).copy())
        return np.asarray(v.heuristic_actions())

    data, _, _ = run_episodes(v, [1, 2, 3, 4], policy, 0.01, rand)
    feats, nbrs, mask, acts, rew, linked, active = data
    n = 6
    np.testing.assert_array_equal(np.stack(seen, 1), mask)  # what the policy saw is what is stored
    assert (mask[..., 0] == 1).all()  # itself, always
    assert (mask[:, :, n:] != 2).all()  # targets have no second layer
    obs = v.reset([1, 2, 3, 4])  # the first decision's true masks: every code-0/2 slot was a member
    true_mask = np.asarray(obs.mask)
    m0 = mask[:, 0]
    assert ((m0 > 0) <= true_mask).all()
    target_slots = nbrs[:, 0] >= n
    np.testing.assert_array_equal((m0 > 0)[target_slots], true_mask[target_slots])  # targets are never dropped
    dropped = (mask[:, :, :n] == 0).mean()
    assert 0 < (mask == 2).sum() and 0 < dropped
    # The network reads code 2 as "in layer 1, not layer 2": unlike 0 or 1 for that slot.
    m = DGN(n, 16, 2, 16, observation="v3")
    ft, nb = torch.from_numpy(feats[:1, :1]), torch.from_numpy(nbrs[:1, :1].astype(np.int64))
    mk = torch.from_numpy(mask[:1, :1].astype(np.float32))
    e, a = np.nonzero(mask[0, 0, :n] == 2) if (mask[0, 0, :n] == 2).any() else (None, None)
    if e is not None:
        q2, _ = m.unroll(ft, nb, mk)
        m1 = mk.clone(); m1[0, 0, e[0], a[0]] = 1.0
        m0_ = mk.clone(); m0_[0, 0, e[0], a[0]] = 0.0
        q1, _ = m.unroll(ft, nb, m1)
        q0, _ = m.unroll(ft, nb, m0_)
        assert not torch.allclose(q2, q1) and not torch.allclose(q2, q0)


def test_message_ages_keep_missed_members_with_their_old_features():
    """member_drop with message_age: a missed agent member stays in the agent's slots, its age
    the decisions since the observer last heard it (at most message_age, never more than the
    decision index), its features those of that decision; the acting network (act_step with
    the randomizer's past) and the training unroll compute the same Q-values; and a network
    whose age input has zero weights is the network without it."""
    from dgn.episodes import to_t_on
    from dgn.model import mask_codes
    rng = np.random.default_rng(5)
    n, A = 5, 3
    v = bp.VecEnv(3, n_agents=n, neighborhood_size=8, observation="v3")
    rand = Randomizer({"member_drop": [0.5, 0.5]}, rng, v.step_size, tiebreaks=True, message_age=A)
    torch.manual_seed(1)
    m = DGN(n, 16, 2, 16, observation="v3", relative_tiebreak=True, message_age=A).eval()
    with torch.no_grad():
        m.encoder.embed[0].weight[:, -1] = torch.randn(16)
    state, acted = [m.initial_state(3 * n)], []
    cpu = torch.device("cpu")

    @torch.no_grad()
    def policy(obs, f, t):
        q, state[0] = m.act_step(*to_t_on(cpu, f, obs.neighbors, obs.mask), state[0], past=rand.past_on(cpu))
        acted.append(q)
        return q.argmax(-1).numpy()

    data, _, _ = run_episodes(v, [1, 2, 3], policy, 0.01, rand)
    feats, nbrs, mask, *_ = data
    member, arrived, age = (x.numpy() for x in mask_codes(torch.from_numpy(mask.astype(np.float32))))
    steps = mask.shape[1]
    assert age.max() == A and (age <= np.arange(steps)[None, :, None, None]).all()
    assert (age[:, :, :, 0] == 0).all() and (age[:, :, n:] == 0).all()  # itself, targets' rows
    assert (nbrs[age > 0] < n).all()  # only agents age
    assert (age == 1).sum() > (age == A).sum() > 0  # ages fall off as 0.5 ** age
    with torch.no_grad():
        q, _ = m.unroll(torch.from_numpy(feats), torch.from_numpy(nbrs.astype(np.int64)),
                        torch.from_numpy(mask.astype(np.float32)))
    np.testing.assert_allclose(q.numpy(), torch.stack(acted, 1).numpy(), atol=1e-5)
    # The stale features are read: the same masks with fresh features give other Q-values.
    e, t, i, k = (int(x[0]) for x in np.nonzero((age > 0) & (np.arange(mask.shape[2]) < n)[None, None, :, None]))
    fresh = m.slot_features(torch.from_numpy(feats[e, t][nbrs[e, t].astype(np.int64)][None]),
                            torch.from_numpy(nbrs[e:e + 1, t].astype(np.int64)), *(torch.from_numpy(x[e:e + 1, t])
                                                                                   for x in (member, arrived, age)))
    old = m.step_features(torch.from_numpy(feats[e:e + 1, t]), torch.from_numpy(nbrs[e:e + 1, t].astype(np.int64)),
                          torch.from_numpy(mask[e:e + 1, t].astype(np.float32)),
                          torch.from_numpy(np.stack([feats[e:e + 1, max(t - a, 0)] for a in range(1, A + 1)], 1)))
    assert not torch.allclose(fresh, old)
    # Zero weights on the age input: the network without it, on any mask.
    plain = DGN(n, 16, 2, 16, observation="v3", relative_tiebreak=True).eval()
    sd = m.state_dict()
    sd["encoder.embed.0.weight"] = sd["encoder.embed.0.weight"][:, :-1]
    plain.load_state_dict(sd)
    with torch.no_grad():
        m.encoder.embed[0].weight[:, -1] = 0.0
        ft, nb, mk = torch.from_numpy(feats), torch.from_numpy(nbrs.astype(np.int64)), torch.from_numpy(np.minimum(mask, 2).astype(np.float32))
        np.testing.assert_allclose(m.unroll(ft, nb, mk)[0].numpy(), plain.unroll(ft, nb, mk)[0].numpy(), atol=1e-6)


def test_target_hold_keeps_an_unheard_targets_columns():
    rng = np.random.default_rng(4)
    v = bp.VecEnv(8, n_agents=3, neighborhood_size=8, observation="v3")
    rand = Randomizer({"target_hold_prob": 1.0, "target_hold_steps": [5, 5]}, rng, v.step_size, tiebreaks=True)
    seen = []

    def policy(obs, f, t):
        seen.append((obs.features.copy(), f.copy()))
        return np.full((8, 3), 4)  # hold: agents stay, targets walk away or not

    run_episodes(v, list(range(8)), policy, 0.01, rand)
    assert rand.held_decisions > 0
    held = 0
    for true, f in seen:
        for j in range(2):
            col = slice(5 + 2 * j, 7 + 2 * j)
            diff = np.abs(f[:, :, col] - true[:, -2 + j:(None if j else -1), 2:4]).max((1, 2))
            held += int((diff > 1e-6).sum())
            # Every node carries the same belief.
            assert (f[:, :, col] == f[:, :1, col]).all()
    assert held > 0
    # Positions themselves are the true ones (no other randomization on).
    np.testing.assert_array_equal(seen[-1][1][:, :, 2:4], seen[-1][0][:, :, 2:4])


def test_dropped_out_agents_are_not_trained_on():
    torch.manual_seed(2)
    m = DGN(3, 16, 2, 16, observation="v2")
    cfg = {"train": {"gamma": 0.95, "n_step": 3}, "demonstrations": {}}
    v = bp.VecEnv(2, n_agents=3, neighborhood_size=5, observation="v2")
    data, _, _ = run_episodes(v, [1, 2], lambda o, f, t: np.full((2, 3), 4), 0.01)
    feats, nbrs, mask, acts, rew, linked, active = data
    batch = (feats, nbrs.astype(np.int64), mask, acts.astype(np.int64), rew, active)
    base, _ = td_loss(m, m, batch, cfg, 0)
    # Changing the actions of an agent marked inactive changes nothing.
    active2 = active.copy()
    active2[:, :, 1] = False
    acts2 = acts.copy()
    acts2[:, :, 1] = 0
    l1, _ = td_loss(m, m, (feats, nbrs.astype(np.int64), mask, acts.astype(np.int64), rew, active2), cfg, 0)
    l2, _ = td_loss(m, m, (feats, nbrs.astype(np.int64), mask, acts2.astype(np.int64), rew, active2), cfg, 0)
    assert abs(float(l1) - float(l2)) < 1e-6
    assert abs(float(base) - float(l1)) > 0


def test_set_overrides_one_known_config_value_and_refuses_the_rest():
    import pytest

    from dgn.train import apply_override

    cfg = {"imitation": {"max_rounds": 100000, "lr": 0.001}, "task": {"observation": "v2", "agents": [3]}}
    apply_override(cfg, "imitation.max_rounds=480")
    apply_override(cfg, "task.observation = \"v3\"")
    apply_override(cfg, "task.agents=[3, 5]")
    assert cfg["imitation"]["max_rounds"] == 480 and cfg["task"]["observation"] == "v3"
    assert cfg["task"]["agents"] == [3, 5]
    for bad, says in [("imitation.max_round=5", "has no imitation.max_round"), ("max_rounds=5", "SECTION.KEY=VALUE"),
                      ("imitation.lr=abc", "not a TOML value"), ("eval.x=1", "has no eval.x")]:
        with pytest.raises(ValueError, match=says):
            apply_override(cfg, bad)
    assert cfg["imitation"] == {"max_rounds": 480, "lr": 0.001}


def test_compare_groups_and_the_spread_over_seeds():
    import argparse

    import pytest

    from dgn.compare import mean_std, parse_group

    assert parse_group("pure RL=runs/a, runs/b") == ("pure RL", ["runs/a", "runs/b"])
    for bad in ("runs/a", "=runs/a", "name="):
        with pytest.raises(argparse.ArgumentTypeError, match="NAME=RUN_DIR"):
            parse_group(bad)
    assert mean_std([90.0, 92.0, 94.0]) == "92.00 ± 2.00"  # the sample std (ddof 1), as across seeds
    assert mean_std([90.0]) == "90.00"


def test_attach_selection_records_the_choice_and_leaves_the_models_alone(tmp_path):
    import json

    from dgn.export import main as export_main

    manifest = {"format": "swarmctl-dgn", "training": {"seed": 1, "method": "pure RL (no demonstrations)"}}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    (tmp_path / "agent.onnx").write_bytes(b"weights")
    export_main(["--out", str(tmp_path), "--attach-selection", "best of 6 runs on the validation scenarios"])
    got = json.loads((tmp_path / "manifest.json").read_text())
    assert got["training"] == {**manifest["training"], "selection": "best of 6 runs on the validation scenarios"}
    assert (tmp_path / "agent.onnx").read_bytes() == b"weights"


def test_co_located_within_writes_the_action_selection_the_runtime_reads(tmp_path):
    import json

    import pytest

    from dgn.export import main as export_main
    from dgn.merges import co_located_ranks

    manifest = {"format": "swarmctl-dgn", "task": {"step": 0.05}, "training": {"seed": 1}}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    (tmp_path / "agent.onnx").write_bytes(b"weights")
    export_main(["--out", str(tmp_path), "--co-located-within", "0.025"])
    got = json.loads((tmp_path / "manifest.json").read_text())
    assert got["action_selection"] == {"rule": "co_located_rank", "within": 0.025}
    assert got["training"] == manifest["training"] and (tmp_path / "agent.onnx").read_bytes() == b"weights"
    with pytest.raises(SystemExit, match="at most the task's step 0.05"):
        export_main(["--out", str(tmp_path), "--co-located-within", "0.3"])
    # The ranks: three agents at one point get 0, 1, 2 in tie-break order; one a step away, 0.
    xy = np.array([[[0.4, 0.6], [0.41, 0.6], [0.4, 0.59], [0.45, 0.6]]])
    tb = np.array([[0.7, 0.2, 0.5, 0.1]])
    assert co_located_ranks(xy, tb, 0.025).tolist() == [[2, 0, 1, 0]]


def test_a_run_with_co_located_ranks_acts_and_validates_as_the_runtime_selects():
    import pytest

    from dgn.episodes import co_located_within, greedy_actions

    # Agents 0 and 2 at one point (2 first in tie-break order), agent 1 alone.
    f = np.zeros((1, 5, 9), np.float32)
    f[0, :3, 1] = [0.6, 0.3, 0.1]
    f[0, :3, 2:4] = [[0.5, 0.5], [0.8, 0.2], [0.51, 0.5]]
    q = torch.tensor([[[0.0, 3, 2, 1, 0, 0, 0, 0, 0]] * 3])
    assert greedy_actions(q, f, None).tolist() == [[1, 1, 1]]  # the argmax
    assert greedy_actions(q, f, 0.025).tolist() == [[2, 1, 1]]  # agent 0 has one agent before it: its second best
    cfg = {"task": {"observation": "v3"}, "model": {"co_located_within": 0.025}}
    assert co_located_within(cfg) == 0.025 and co_located_within({"task": {}, "model": {}}) is None
    for bad in ({"task": {"observation": "v2"}, "model": {"co_located_within": 0.025}},
                {"task": {"observation": "v3"}, "model": {"co_located_within": 0}}):
        with pytest.raises(ValueError, match="co_located_within"):
            co_located_within(bad)


def test_device_auto_is_the_cpu_without_a_gpu_and_cuda_is_refused_clearly():
    import pytest

    from dgn import train

    try:
        if torch.cuda.is_available():
            pytest.skip("this machine has a CUDA device")
        assert train.use_device("auto") == torch.device("cpu")
        with pytest.raises(ValueError, match="sees no CUDA device; use --device cpu or auto"):
            train.use_device("cuda")
        assert train.device() == torch.device("cpu"), "a refused device changes nothing"
        m = DGN(3, 16, 2, 16).to(train.device())
        assert m.initial_state(4)[0].device == torch.device("cpu")
    finally:
        train.use_device("cpu")

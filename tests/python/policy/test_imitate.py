"""dgn.imitate: the DAgger loop labels what the centralized heuristic would do and learns it."""

import os
import sys

import numpy as np
import pytest
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "../../../training"))

import bridging_py as bp  # noqa: E402
from dgn.imitate import Imitator  # noqa: E402
from dgn.train import run_episodes  # noqa: E402


def config(beta: float, sizes=(3,), randomization=None) -> dict:
    cfg = {
        "task": {"agents": list(sizes), "observation": "v2", "neighborhood_size": 8},
        "model": {"hidden": 16, "heads": 2, "lstm": 16},
        "imitation": {"envs": 4, "max_rounds": 1, "max_minutes": 1, "beta_start": beta, "beta_end": beta,
                      "beta_decay_rounds": 1, "epsilon": 0.0, "updates_per_round": 1, "batch_agent_decisions": 1200,
                      "dataset_episodes": 64, "dataset_mb": 50, "lr": 0.01, "grad_clip": 10.0, "eval_every_rounds": 100,
                      "checkpoint_every_s": 1000},
        "eval": {"validation_seed": 1000, "scenarios": 4, "validation_sizes": [3]},
    }
    if randomization:
        cfg["randomization"] = randomization
    return cfg


def test_with_beta_one_the_swarm_flies_the_heuristic_and_the_labels_are_its_actions(tmp_path):
    im = Imitator(config(1.0), seed=3, run_dir=str(tmp_path))
    seeds = [bp.derive_seed(3, i, 7) for i in range(4)]  # the seeds play_round draws (PURPOSE_TRAIN)
    cov, _ = im.play_round(3, 1.0)
    env = bp.VecEnv(4, n_agents=3, neighborhood_size=8, observation="v2")
    data, _, ref_cov = run_episodes(env, seeds, lambda obs, f, t: env.heuristic_actions(), 0.01)
    np.testing.assert_array_equal(cov, ref_cov)
    d = im.data[3]
    assert d.size == 4
    np.testing.assert_array_equal(d.actions[:4], data[3])
    np.testing.assert_array_equal(d.feats[:4], data[0])


def test_with_beta_zero_the_network_flies_and_the_heuristic_still_labels(tmp_path):
    torch.manual_seed(0)
    im = Imitator(config(0.0), seed=3, run_dir=str(tmp_path))
    cov, _ = im.play_round(3, 0.0)
    d = im.data[3]
    # An untrained network does not fly the heuristic's trajectory ...
    ref = Imitator(config(1.0), seed=3, run_dir=str(tmp_path / "ref"))
    ref.play_round(3, 1.0)
    assert not np.array_equal(d.feats[:4], ref.data[3].feats[:4])
    # ... and each label is the heuristic's action in the state the network led the swarm into:
    # replaying the network's own moves (recovered from the positions) reproduces the labels.
    env = bp.VecEnv(4, n_agents=3, neighborhood_size=8, observation="v2")
    env.reset([bp.derive_seed(3, i, 7) for i in range(4)])
    for t in range(env.episode_steps - 1):
        np.testing.assert_array_equal(d.actions[:4, t], env.heuristic_actions())
        delta = np.rint((d.feats[:4, t + 1, :3, 2:4] - d.feats[:4, t, :3, 2:4]) / env.step_size).astype(int)
        moves = (np.sign(delta[..., 0]) + 1) * 3 + (np.sign(delta[..., 1]) + 1)
        env.step(moves)
    assert cov.mean() < 50.0


def test_updates_learn_the_labels(tmp_path):
    torch.manual_seed(1)
    cfg = config(1.0)
    cfg["imitation"]["batch_agent_decisions"] = 2400
    im = Imitator(cfg, seed=5, run_dir=str(tmp_path))
    for _ in range(2):
        im.play_round(3, 1.0)
    first = [im.update() for _ in range(3)]
    for _ in range(120):
        last = im.update()
    assert last[0] < np.mean([f[0] for f in first]) * 0.7
    assert last[1] > 0.5 > np.mean([f[1] for f in first])


def test_separated_labels_never_land_two_agents_on_one_point_and_keep_the_rest():
    from dgn.imitate import separated

    step = 0.05
    # Env 0: agent 1 would move onto agent 0's point (0 holds), agent 2 moves freely.
    # Env 1: agents 0 and 1 move onto one point from either side; agent 2 is out of the graph.
    xy = np.array([[[0.30, 0.40], [0.30, 0.45], [0.60, 0.60]],
                   [[0.50, 0.50], [0.60, 0.50], [0.55, 0.50]]])
    hold, down, up, right, left = 4, 3, 5, 7, 1
    actions = np.array([[hold, down, up], [right, left, hold]])
    active = np.array([[True, True, True], [True, True, False]])
    out = separated(xy, actions, active, step)
    assert out[0, 0] == hold and out[0, 2] == up, "agents without a conflict keep their labels"
    assert out[1, 0] == right and out[1, 2] == hold
    signs = np.array([[i // 3 - 1, i % 3 - 1] for i in range(9)])
    land = np.clip(xy + signs[out] * step, 0, 1)
    for e in range(2):
        pts = [tuple(np.round(land[e, i], 6)) for i in range(3) if active[e, i]]
        assert len(set(pts)) == len(pts), f"env {e}: {pts}"
    # The moved agent lands next to where it was heading (one step away), not anywhere.
    assert np.abs(land[0, 1] - np.array([0.30, 0.40])).max() == pytest.approx(step)
    # Env 1: agent 2 (inactive) may share agent 0's landing point (0.55, 0.50): it is not in the graph.
    np.testing.assert_allclose(land[1, 0], [0.55, 0.50])


def test_the_separated_heuristic_bridges_as_well_and_never_co_locates():
    from dgn.imitate import separated

    n, s = 5, 20
    env = bp.VecEnv(s, n_agents=n, neighborhood_size=8, observation="v2")
    covs = []
    for sep in (False, True):
        obs = env.reset([bp.derive_seed(1000, i, 0) for i in range(s)])
        linked, shared = np.zeros(s), 0
        for _ in range(env.episode_steps):
            a = env.heuristic_actions()
            if sep:
                a = separated(obs.features[:, :n, 2:4], a, obs.active, env.step_size)
            r = env.step(a)
            obs, linked = r.obs, linked + r.linked
            xy = obs.features[:, :n, 2:4]
            d = np.abs(xy[:, :, None] - xy[:, None]).max(-1) + np.eye(n)[None]
            shared += int((d < 1e-6).any((1, 2)).sum())
        covs.append((linked.mean(), shared))
    (plain, plain_shared), (sep_cov, sep_shared) = covs
    assert plain_shared > 0, "the plain heuristic does pass agents through one point"
    assert sep_shared == 0
    assert sep_cov >= plain - 1.0


def test_crowded_marks_agents_with_an_active_neighbour_within_the_distance():
    from dgn.imitate import crowded

    xy = np.array([[[0.1, 0.1], [0.2, 0.1], [0.5, 0.5], [0.55, 0.6]]])
    active = np.array([[True, True, True, False]])
    np.testing.assert_array_equal(crowded(xy, active, 0.1), [[True, True, False, False]])
    np.testing.assert_array_equal(crowded(xy, np.ones((1, 4), bool), 0.1), [[True, True, True, True]])


def test_first_link_window_spans_the_decisions_around_each_episodes_first_link():
    from dgn.imitate import first_link_window

    linked = np.zeros((3, 10), bool)
    linked[0, 4:] = True          # first link at decision 4
    linked[1, [0, 7]] = True      # at 0: nothing before it
    np.testing.assert_array_equal(first_link_window(linked, 1, 2)[0], [0, 0, 0, 1, 1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(first_link_window(linked, 1, 2)[1], [1, 1, 1, 0, 0, 0, 0, 0, 0, 0])
    assert not first_link_window(linked, 1, 2)[2].any()  # never linked


def test_first_link_weight_puts_the_loss_on_the_window(tmp_path):
    import copy
    import torch.nn.functional as F
    from dgn.imitate import first_link_window
    from dgn.train import tensor

    torch.manual_seed(2)
    cfg = config(1.0)
    cfg["imitation"].update(first_link_weight=1e9, first_link_window=[0, 1])
    im = Imitator(cfg, seed=5, run_dir=str(tmp_path))
    im.play_round(3, 1.0)
    assert im.data[3].linked[:4].any(1).all()  # the heuristic links every episode
    rng = copy.deepcopy(im.rng)
    rng.choice(1, p=[1.0])  # update() draws the size first (one size here), then the episodes
    bsz = max(2, int(round(cfg["imitation"]["batch_agent_decisions"] / (3 * im.steps))))
    feats, nbrs, mask, labels, _r, active, linked = im.data[3].sample(rng, bsz, with_linked=True)
    with torch.no_grad():
        q, _ = im.online.unroll(tensor(feats), tensor(nbrs), tensor(mask.astype(np.float32)))
    ce = F.cross_entropy(q.reshape(-1, q.shape[-1]), tensor(labels).reshape(-1), reduction="none").reshape(labels.shape)
    window = first_link_window(linked, 0, 1)[:, :, None] & active
    loss, _ = im.update()
    np.testing.assert_allclose(loss, float(ce[torch.from_numpy(window)].mean()), rtol=1e-4)
    assert abs(loss - float(ce.mean())) > 1e-3  # the window's loss is not the whole episode's


def test_v3_training_draws_fresh_ascending_tiebreaks_each_episode_and_validation_sees_the_runtimes(tmp_path):
    cfg = config(1.0)
    cfg["task"]["observation"] = "v3"
    im = Imitator(cfg, seed=3, run_dir=str(tmp_path))
    im.play_round(3, 1.0)
    im.play_round(3, 1.0)
    f = im.data[3].feats[:8]  # [E,T,V,9], two rounds of 4 episodes
    tb = f[:, :, :3, 1]
    assert ((tb >= 0.0) & (tb < 1.0)).all()
    # Fixed within an episode, ascending in agent index, different in every episode.
    np.testing.assert_array_equal(tb, np.repeat(tb[:, :1], tb.shape[1], axis=1))
    assert (np.diff(tb[:, 0], axis=-1) > 0).all()
    assert len({tuple(r) for r in tb[:, 0]}) == 8
    # The targets' column is 0; the clean env (validation, the runtime) has the fixed hash.
    assert (f[:, :, 3:, 1] == 0.0).all()
    env = bp.VecEnv(1, n_agents=3, neighborhood_size=8, observation="v3")
    clean = env.reset([1]).features[0, :, 1]
    np.testing.assert_array_equal(clean, bp.VecEnv(1, n_agents=3, neighborhood_size=8, observation="v3").reset([2]).features[0, :, 1])
    assert list(bp.FEATURE_NAMES_V3) == ["node_type", "tiebreak", "x", "y", "last_action", "t1_x", "t1_y", "t2_x", "t2_y"]


def test_a_warm_start_keeps_the_network_but_the_reset_columns_and_takes_this_runs_normalization(tmp_path):
    torch.manual_seed(2)
    src = Imitator(config(1.0), seed=1, run_dir=str(tmp_path / "v2"))
    path = str(tmp_path / "v2" / "best.pt")
    torch.save({"online": src.online.state_dict(), "episodes": 7}, path)
    cfg = config(1.0)
    cfg["task"]["observation"] = "v3"
    cfg["imitation"].update({"init_from": "v2/best.pt", "init_reset_columns": [1]})
    im = Imitator(cfg, seed=1, run_dir=str(tmp_path / "v3"), config_dir=str(tmp_path))
    a, b = src.online.state_dict(), im.online.state_dict()
    w_src, w = a["encoder.embed.0.weight"], b["encoder.embed.0.weight"]
    assert (w[:, 1] == 0).all() and (w_src[:, 1] != 0).any()
    torch.testing.assert_close(w[:, [0] + list(range(2, w.shape[1]))], w_src[:, [0] + list(range(2, w.shape[1]))])
    for k in a:
        if k not in ("encoder.embed.0.weight", "encoder.norm.offset", "encoder.norm.scale"):
            torch.testing.assert_close(b[k], a[k])
    assert b["encoder.norm.offset"][1] == 0.5 and b["encoder.norm.scale"][1] == 2.0
    assert a["encoder.norm.scale"][1] == 1.0 / 8.0
    assert im.init_from["episodes"] == 7 and im.init_from["reset_columns"] == [1]
    # A network of another shape is refused, by name.
    other = config(1.0)
    other["model"]["hidden"] = 8
    torch.save({"online": Imitator(other, seed=1, run_dir=str(tmp_path / "o")).online.state_dict()}, path)
    with pytest.raises(Exception):
        Imitator(cfg, seed=1, run_dir=str(tmp_path / "v3b"), config_dir=str(tmp_path))


def test_the_relative_tiebreak_input_says_which_co_located_agent_is_lower_and_warm_starts_at_zero(tmp_path):
    from dgn.model import model_of
    cfg = config(1.0)
    cfg["task"]["observation"] = "v3"
    cfg["model"]["relative_tiebreak"] = True
    m = model_of(cfg, 3)
    assert m.encoder.embed[0].in_features == 16
    # Two agents at one point, told apart only by the tie-break: their latents differ.
    f = torch.zeros(2, 2, 9)
    f[:, :, 2:4] = 0.5
    f[0, 0, 1], f[0, 1, 1] = 0.2, 0.7
    f[1, 0, 1], f[1, 1, 1] = 0.7, 0.2
    h = m.encoder(f, torch.ones(2, 2))
    assert (h[0] - h[1]).abs().max() > 1e-6
    with pytest.raises(ValueError):
        model_of({"task": {"observation": "v2"}, "model": {**cfg["model"]}}, 3)
    # Warm start from a v2 network: the new input's weights start at zero.
    torch.manual_seed(4)
    src = Imitator(config(1.0), seed=1, run_dir=str(tmp_path / "v2"))
    torch.save({"online": src.online.state_dict()}, str(tmp_path / "v2" / "best.pt"))
    cfg["imitation"].update({"init_from": "v2/best.pt", "init_reset_columns": [1]})
    w = Imitator(cfg, seed=1, run_dir=str(tmp_path / "v3"), config_dir=str(tmp_path)).online.state_dict()["encoder.embed.0.weight"]
    assert w.shape[1] == 16 and (w[:, 15] == 0).all() and (w[:, 1] == 0).all()
    torch.testing.assert_close(w[:, 2:15], src.online.state_dict()["encoder.embed.0.weight"][:, 2:15])

"""The bindings: the PettingZoo ParallelEnv API, and the vector env's graph observations."""

import numpy as np
import pytest

import bridging_py as bp


def test_parallel_env_passes_the_pettingzoo_api_test():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(bp.parallel_env(), num_cycles=150)


def test_parallel_episode_lasts_100_decisions_and_shares_the_reward():
    env = bp.parallel_env()
    obs, _ = env.reset(seed=3)
    assert set(obs) == {"agent_0", "agent_1", "agent_2"}
    steps = 0
    while env.agents:
        obs, rew, term, trunc, info = env.step({a: 4 for a in env.agents})
        steps += 1
        assert len(set(rew.values())) == 1
    assert steps == 100 and all(trunc.values())


def test_vector_observations_agree_with_the_adjacency():
    v = bp.VecEnv(8)
    obs = v.reset(range(8))
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs = v.step(rng.integers(0, 9, size=(8, 3))).obs
    e, n_nodes, k = obs.neighbors.shape
    for i in range(e):
        for node in range(n_nodes):
            members = obs.neighbors[i, node][obs.mask[i, node]]
            assert members[0] == node
            assert list(members[1:]) == list(np.flatnonzero(obs.adjacency[i, node]))
    assert obs.features.shape == (8, 5, 9) and obs.features.dtype == np.float32
    np.testing.assert_array_equal(obs.features[:, :, 1], np.tile(np.arange(1, 6), (8, 1)))


def test_same_seed_same_episode_and_scenario_seeds_follow_the_protocol():
    a, b = bp.VecEnv(2), bp.VecEnv(2)
    seeds = [bp.derive_seed(0, i, 0) for i in range(2)]
    oa, ob = a.reset(seeds), b.reset(seeds)
    np.testing.assert_array_equal(oa.features, ob.features)
    acts = np.full((2, 3), 8)
    np.testing.assert_array_equal(a.step(acts).obs.features, b.step(acts).obs.features)


def test_heuristic_links_the_targets_most_of_the_time():
    v = bp.VecEnv(16)
    v.reset(range(16))
    linked = 0.0
    for _ in range(100):
        linked += v.step(v.heuristic_actions()).linked.mean()
    assert linked > 70


def test_bad_actions_are_refused():
    v = bp.VecEnv(2)
    v.reset([0, 1])
    with pytest.raises(ValueError):
        v.step(np.full((2, 3), 9))
    with pytest.raises(ValueError):
        v.step(np.zeros((3, 3)))


def test_numpy_reference_builds_the_same_observation_layout():
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "../../../training"))
    from bench_env import NumpyBridging

    ref = NumpyBridging(4)
    feats, nbrs, mask, adj = ref.reset()
    assert feats.shape == (4, 5, 9) and nbrs.shape == (4, 5, 5) and mask.shape == (4, 5, 5)
    # Agents start where the Rust env puts them, 0.1 apart: the middle one sees both others.
    v = bp.VecEnv(4)
    obs = v.reset(range(4))
    np.testing.assert_allclose(feats[:, :3, :5], obs.features[:, :3, :5])
    # (Targets differ: the reference draws its own random numbers.) Agent-agent edges agree.
    np.testing.assert_array_equal(adj[:, :3, :3], obs.adjacency[:, :3, :3])
    rng = np.random.default_rng(1)
    for _ in range(100):
        (feats, nbrs, mask, adj), reward, linked = ref.step(rng.integers(0, 9, (4, 3)))
        d = np.linalg.norm(ref.targets[:, 0] - ref.targets[:, 1], axis=-1)
        assert ((d >= 0.5 - 1e-9) & (d <= 0.7 + 1e-9)).all()
        for i in range(4):
            for node in range(5):
                members = nbrs[i, node][mask[i, node]]
                assert members[0] == node
                assert list(members[1:]) == list(np.flatnonzero(adj[i, node]))
        assert np.all(reward[linked] == 100.0)

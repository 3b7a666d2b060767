"""dgn.lookahead: the relay heuristic with a one-step lookahead over the targets' walk."""

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "../../../training"))

import bridging_py as bp  # noqa: E402
from dgn.lookahead import Lookahead, coverage  # noqa: E402
from dgn.rollout import teacher_of  # noqa: E402


def env_of(scenarios: int, n: int = 3, seed: int = 10000):
    env = bp.VecEnv(scenarios, n_agents=n, neighborhood_size=8, observation="v3")
    obs = env.reset([bp.derive_seed(seed, i, 0) for i in range(scenarios)])
    return env, obs


def test_the_targets_next_positions_are_always_among_the_walks_outcomes():
    # The lookahead's model of the walk (legal moves, T1 then T2 against T1's new position) must
    # be the environment's: every step the task model really takes is one of its outcomes.
    env, obs = env_of(20)
    look = Lookahead(env.config)
    for _ in range(env.episode_steps):
        before = [env.positions(e)[1] for e in range(env.n_envs)]
        env.step(np.asarray(env.heuristic_actions()))
        for e in range(env.n_envs):
            a, b, w = look.target_outcomes(np.asarray(before[e][0]), np.asarray(before[e][1]))
            assert w.sum() == pytest.approx(1.0)
            t1, t2 = (np.asarray(p) for p in env.positions(e)[1])
            hit = (np.abs(a - t1).max(1) < 1e-9) & (np.abs(b - t2).max(1) < 1e-9)
            assert hit.any(), (before[e], (t1, t2))


def test_the_teacher_is_never_less_likely_to_stay_linked_than_the_heuristic_and_keeps_its_sure_actions():
    env, obs = env_of(30)
    look = Lookahead(env.config)
    changed = kept_sure = 0
    for _ in range(40):
        h = np.asarray(env.heuristic_actions())
        a = look.actions(env, h, np.asarray(obs.active, bool))
        for e in range(env.n_envs):
            agents, targets, _ = env.positions(e)
            agents, t1, t2 = np.asarray(agents), np.asarray(targets[0]), np.asarray(targets[1])
            place = lambda acts: np.clip(agents + look.moves[acts], 0.0, 1.0)[None]  # noqa: E731
            p_h = look.linked_probability(place(h[e]), t1, t2)[0]
            p_a = look.linked_probability(place(a[e]), t1, t2)[0]
            assert p_a >= p_h - 1e-12
            if p_h >= 1.0 - 1e-9:
                kept_sure += 1
                np.testing.assert_array_equal(a[e], h[e])
            if (a[e] != h[e]).any():
                changed += 1
                assert p_a > p_h
                landed = place(a[e])[0]
                assert len({tuple(np.round(p, 9)) for p in landed}) == len(landed), "two agents on one point"
        obs = env.step(a).obs
    assert changed > 0 and kept_sure > 0


def test_it_is_the_heuristic_where_it_does_not_apply():
    env, obs = env_of(4, n=4)
    look = Lookahead(env.config)
    h = np.asarray(env.heuristic_actions())
    np.testing.assert_array_equal(look.actions(env, h, np.asarray(obs.active, bool)), h)
    env3, obs3 = env_of(4)
    h3 = np.asarray(env3.heuristic_actions())
    inactive = np.zeros_like(np.asarray(obs3.active, bool))
    np.testing.assert_array_equal(look.actions(env3, h3, inactive), h3)
    static = dict(env3.config, target_motion={"kind": "static"})
    assert not Lookahead(static).applies


def test_it_covers_more_than_the_heuristic_on_protocol_scenarios():
    h, look = coverage(10000, 10, 3, False), coverage(10000, 10, 3, True)
    assert look.mean() > h.mean()


def test_the_imitation_teacher_is_named_in_the_config():
    env, _ = env_of(1)
    assert teacher_of({}, env) is None
    assert teacher_of({"teacher": "relay"}, env) is None
    assert isinstance(teacher_of({"teacher": "lookahead"}, env), Lookahead)
    with pytest.raises(ValueError, match="relay.*lookahead"):
        teacher_of({"teacher": "oracle"}, env)


def test_coordinate_ascent_never_lowers_the_chance_to_stay_linked_at_any_size():
    env, obs = env_of(12, n=5)
    look = Lookahead(env.config)
    changed = 0
    for _ in range(30):
        h = np.asarray(env.heuristic_actions())
        a = h.copy()
        for e in range(env.n_envs):
            agents, targets, _ = env.positions(e)
            agents, tg = np.asarray(agents), np.asarray(targets)
            a[e] = look.coordinate(agents, tg, h[e])
            place = lambda acts: np.clip(agents + look.moves[acts], 0.0, 1.0)  # noqa: E731
            p_h = look.linked_probability(place(h[e])[None], tg[0], tg[1])[0]
            p_a = look.linked_probability(place(a[e])[None], tg[0], tg[1])[0]
            assert p_a >= p_h - 1e-12
            if (a[e] != h[e]).any():
                changed += 1
                assert p_a > p_h and p_h < 1.0
        obs = env.step(a).obs
    assert changed > 0

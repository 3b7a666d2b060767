"""Rollout workers as Ray actors (``--ray``) train exactly as the same workers in this process.

Two rounds of each trainer's smoke config, two workers, once in this process and once as
actors of a local Ray cluster: the recorded metrics (all but the wall times) and the final
weights must be equal. Skipped when Ray is not installed (training/requirements-ray.txt)."""

import json
import os
import sys

import pytest
import torch

HERE = os.path.dirname(__file__)
TRAINING = os.path.join(HERE, "../../../training")
sys.path.insert(0, TRAINING)

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -r training/requirements-ray.txt)")

from dgn.imitate import Imitator  # noqa: E402
from dgn.rollout import Rollouts, shares  # noqa: E402
from dgn.train import Trainer, load_config  # noqa: E402

TIMES = {"minutes", "round_s"}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"py_modules": [os.path.join(TRAINING, "dgn")]})
    yield
    ray.shutdown()


def records(run_dir):
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return [{k: v for k, v in json.loads(line).items() if k not in TIMES} for line in f]


def weights(run_dir):
    return torch.load(os.path.join(run_dir, "ckpt.pt"), weights_only=False, map_location="cpu")["online"]


@pytest.fixture(autouse=True)
def no_plots(monkeypatch):
    import dgn.imitate
    import dgn.train
    for m in (dgn.train, dgn.imitate):
        monkeypatch.setattr(m, "plot_safely", lambda run_dir: None)


def run(make, mode, cfg, run_dir, ray_address):
    torch.set_num_threads(1)
    trainer = make(cfg, str(run_dir))
    trainer.use_rollouts(Rollouts(cfg, 1, mode, workers=2, ray_address=ray_address, threads=1))
    trainer.train()
    return records(run_dir), weights(run_dir)


def assert_same(a, b):
    (ra, wa), (rb, wb) = a, b
    assert ra == rb
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k


def test_shares_split_a_round_in_episode_order():
    assert shares(4, 1) == [(0, 4)]
    assert shares(5, 2) == [(0, 3), (3, 5)]
    with pytest.raises(ValueError):
        shares(2, 3)


def test_imitation_on_ray_equals_local(tmp_path, local_ray):
    cfg = load_config(os.path.join(TRAINING, "configs/smoke-imitate.toml"))
    # Kept fast: one swarm size, a small network, small batches.
    cfg["imitation"].update(max_rounds=2, eval_every_rounds=2, size_weights=[1], batch_agent_decisions=1200)
    cfg["task"]["agents"] = [3]
    cfg["model"].update(hidden=16, heads=2, lstm=16)
    cfg["eval"].update(scenarios=2, validation_sizes=[3])

    def make(c, d):
        return Imitator(c, 1, d)

    local = run(make, "imitate", cfg, tmp_path / "local", None)
    on_ray = run(make, "imitate", cfg, tmp_path / "ray", "local")
    assert [r["kind"] for r in local[0]].count("train") == 2
    assert_same(local, on_ray)


def test_q_learning_on_ray_equals_local(tmp_path, local_ray):
    cfg = load_config(os.path.join(TRAINING, "configs/smoke.toml"))
    cfg["eval"]["scenarios"] = 2

    def make(c, d):
        return Trainer(c, 1, d, "smoke.toml")

    local = run(make, "train", cfg, tmp_path / "local", None)
    on_ray = run(make, "train", cfg, tmp_path / "ray", "local")
    assert [r["kind"] for r in local[0]].count("train") == 2  # 8 episodes, 4 a round
    assert_same(local, on_ray)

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

"""The deconfliction check of training/README.md, "Ranks in the loop": a checkpoint with the co-located ranks
(`rank`), with a centralized deconfliction of landing points (`deconf`: in tie-break order each agent takes its best
action that lands nowhere an earlier one lands), and both.

    python checks/deconf.py CKPT SIZES SEED    (e.g. runs/imitate-v3split-s1/best.pt 3,5 10000)
"""
import sys, numpy as np, torch
sys.path.insert(0, __import__('os').path.join(__import__('os').path.dirname(__file__), '..'))
from dgn.episodes import greedy_actions
from dgn.merges import load_checkpoint, run
from dgn.train import to_t
torch.set_num_threads(1)
n_list = [int(x) for x in sys.argv[2].split(',')]; seed = int(sys.argv[3])
m, _ = load_checkpoint(sys.argv[1])
signs = np.array([[i // 3 - 1, i % 3 - 1] for i in range(9)], np.float64)
W = 0.025
for n in n_list:
  for mode in ['rank', 'deconf', 'both']:
    st = [m.initial_state(100 * n)]
    @torch.no_grad()
    def act(env, obs):
        f = obs.features
        q, st[0] = m.act_step(*to_t(f, obs.neighbors, obs.mask), st[0])
        order = torch.sort(q, dim=-1, descending=True, stable=True).indices.numpy()  # E,N,9
        xy = f[:, :n, 2:4].astype(np.float64); tb = f[:, :n, 1]
        E = xy.shape[0]
        if mode == 'rank':
            return greedy_actions(q, f, W)
        step = env.step_size
        cand = np.clip(xy[:, :, None, :] + signs[None, None] * step, 0, 1)
        out = order[:, :, 0].copy()
        if mode == 'both':
            out = greedy_actions(q, f, W)
        seq = np.argsort(tb, 1)
        for e in range(E):
            lands = []
            for i in seq[e]:
                pick = None
                for k in range(9) if mode == 'deconf' else [None]:
                    a = order[e, i, k] if k is not None else out[e, i]
                    p = cand[e, i, a]
                    if all(np.abs(p - l).max() >= W for l in lands):
                        pick = a; break
                if pick is None: pick = out[e, i] if mode=='both' else order[e, i, 0]
                if mode == 'both':
                    p = cand[e, i, pick]
                    if any(np.abs(p - l).max() < W for l in lands):
                        for k in range(9):
                            a = order[e, i, k]; p2 = cand[e, i, a]
                            if all(np.abs(p2 - l).max() >= W for l in lands): pick = a; break
                out[e, i] = pick; lands.append(cand[e, i, pick])
        return out
    cov, merged, *_ = run(n, seed, 100, act, 'v3')
    print(n, mode, f'{cov.mean():.2f}', merged.sum(), flush=True)

"""The ensemble check of training/README.md, "Ranks in the loop": greedy episodes with the log-softmax of several
checkpoints averaged and the co-located ranks (within 0.025), on the protocol scenarios of SEED.

    python checks/ens.py CKPT[,CKPT...] SIZES SEED    (e.g. runs/imitate-v3split-s1/best.pt,runs/imitate-v3split-s2/best.pt 3,5 10000)
"""
import sys, torch
sys.path.insert(0, __import__('os').path.join(__import__('os').path.dirname(__file__), '..'))
from dgn.episodes import greedy_actions
from dgn.merges import load_checkpoint, run
from dgn.train import to_t
torch.set_num_threads(1)
ckpts = sys.argv[1].split(',')
sizes = [int(x) for x in sys.argv[2].split(',')]
seed = int(sys.argv[3]); mode = sys.argv[4] if len(sys.argv) > 4 else 'logp'
W = 0.025
loaded = [load_checkpoint(p) for p in ckpts]
models, obsv = [m for m, _ in loaded], loaded[-1][1]
for n in sizes:
    st = [[m.initial_state(100 * n) for m in models]]
    @torch.no_grad()
    def act(env, obs):
        f = obs.features
        qs = []
        for i, m in enumerate(models):
            q, st[0][i] = m.act_step(*to_t(f, obs.neighbors, obs.mask), st[0][i])
            qs.append(torch.log_softmax(q, -1) if mode == 'logp' else q)
        return greedy_actions(sum(qs) / len(qs), f, W)
    cov, merged, _, _, _ = run(n, seed, 100, act, obsv)
    print(n, 'agents', f'{cov.mean():.2f}', 'merged eps', merged.sum(), flush=True)

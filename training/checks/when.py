"""When a ranked checkpoint loses decisions against the relay heuristic (training/README.md, "Ranks in the
loop", "The decisions around the first link"): per decision bin, the decisions linked by the heuristic and
not by the network, and the reverse; then, for each, the mean first linked decision and the unlinked
decisions after it by their distance from it (30: 30 or more); last, for the network, the chains it breaks
in the three decisions after its first link: how many break on a decision where some agent's action is not
the heuristic's in that state, or where some agent took a ranked (not its best) action, and how many
members (itself included, of the 5 nodes at 3 agents) an agent's neighbourhood holds on average.

    python checks/when.py CKPT N SEED    (e.g. runs/imitate-v3split-s1/best.pt 3 10000)
"""
import sys, numpy as np, torch
sys.path.insert(0, __import__('os').path.join(__import__('os').path.dirname(__file__), '..'))
import bridging_py as bp
from dgn.episodes import greedy_actions
from dgn.merges import co_located_ranks, load_checkpoint
from dgn.train import to_t
torch.set_num_threads(1)
n = int(sys.argv[2]); seed = int(sys.argv[3]); S=100
m, _ = load_checkpoint(sys.argv[1])
def play(act):
    env = bp.VecEnv(S, n_agents=n, neighborhood_size=8, observation='v3')
    obs = env.reset([bp.derive_seed(seed, i, 0) for i in range(S)])
    L = []
    for t in range(env.episode_steps):
        r = env.step(act(env, obs)); obs = r.obs; L.append(np.asarray(r.linked))
    return np.stack(L, 1)
st = [m.initial_state(S * n)]
@torch.no_grad()
def act(env, obs):
    f = obs.features
    q, st[0] = m.act_step(*to_t(f, obs.neighbors, obs.mask), st[0])
    a = greedy_actions(q, f, 0.025)
    seen['differs'].append((a != np.asarray(env.heuristic_actions())).any(1))
    seen['ranked'].append((co_located_ranks(f[:, :n, 2:4], f[:, :n, 1], 0.025) > 0).any(1))
    seen['members'].append(np.asarray(obs.mask)[:, :n].sum(-1).mean())
    return a
seen = {'differs': [], 'ranked': [], 'members': []}
d = play(act); h = play(lambda env, obs: env.heuristic_actions())
lost = (h > d); won = (d > h)
T = d.shape[1]
bins = [0,5,10,15,20,30,50,75,100]
print('decision bins', bins)
print('lost', [int(lost[:, a:b].sum()) for a,b in zip(bins, bins[1:])])
print('won ', [int(won[:, a:b].sum()) for a,b in zip(bins, bins[1:])])
print('first link dgn median', np.median(d.argmax(1)), 'heur', np.median(h.argmax(1)))
fl = d.argmax(1) - h.argmax(1)
print('first-link later by', np.bincount(np.clip(fl+5,0,15)))

for name, x in (('dgn', d), ('heur', h)):
    first = x.argmax(1)
    after = [t for i in range(S) for t in np.nonzero(~x[i, first[i]:].astype(bool))[0]]
    print(name, 'first link mean', first.mean(), 'unlinked after it', len(after),
          'by distance', np.bincount(np.minimum(after, 30), minlength=31).tolist())
differs, ranked = np.stack(seen['differs'], 1), np.stack(seen['ranked'], 1)
first = d.argmax(1)
breaks = [(i, t) for i in range(S) for t in range(first[i] + 1, min(first[i] + 4, T)) if d[i, t - 1] and not d[i, t]]
print('dgn: chains broken 1-3 decisions after the first link', len(breaks), 'with an action not the heuristic\'s',
      sum(int(differs[i, t]) for i, t in breaks), 'with a ranked action', sum(int(ranked[i, t]) for i, t in breaks),
      '; members per agent neighbourhood', round(float(np.mean(seen['members'])), 2))

"""The DGN network, split where the paper splits it across the radio link.

- :class:`Encoder` (every node, agents and targets): node encoder + first multi-head graph
  attention layer over the node's own one-hop neighborhood. Its output ``h1`` is the latent a
  node shares with its neighbors.
- :class:`AgentCore` (agents only): second attention layer over the neighbors' ``h1``, one LSTM
  cell (written as explicit matmuls so the ONNX export has no LSTM op), dueling head.

Neighborhoods have a fixed size ``K`` with a mask (1 = real member, member 0 = the node
itself). Masked members get an additive -1e9 attention score, i.e. weight exactly 0, so padding
never changes an output. The same modules run batched over ``[..., K, F]`` in training and with
batch 1 in the exported models.
"""

from __future__ import annotations

import torch
from torch import nn

NODE_FEATURES = 9
N_ACTIONS = 9
# Feature columns 2, 3 are the node's (x, y).
XY = slice(2, 4)


class Normalizer(nn.Module):
    """``(raw - offset) * scale`` per feature column; the values go into the manifest."""

    def __init__(self, offset, scale):
        super().__init__()
        self.register_buffer("offset", torch.tensor(offset, dtype=torch.float32))
        self.register_buffer("scale", torch.tensor(scale, dtype=torch.float32))

    def forward(self, x):
        return (x - self.offset) * self.scale


def normalization_for(n_agents: int, observation: str = "v1"):
    """The normalization trained with: last action to [0, 1], coordinates from [0, 1] to
    [-2, 2] (a step of 0.05 becomes 0.2), and column 1:

    - observation ``v1``: the node id to (0, 1], i.e. scaled by ``1/(n_agents+2)``: the one
      feature whose scale depends on the swarm size;
    - observation ``v2`` (size-free): the node's degree, capped at 16 by the task model, times
      1/8 (so in [0, 2]); ``n_agents`` is ignored;
    - observation ``v3`` (size-free): the agent's tie-break, from [0, 1) to [-1, 1) (a
      target's 0 becomes -1); ``n_agents`` is ignored.
    """
    offset = [0.0, 0.0, 0.5, 0.5, 0.0, 0.5, 0.5, 0.5, 0.5]
    if observation == "v1":
        col1 = 1.0 / (n_agents + 2)
    elif observation == "v2":
        col1 = 1.0 / 8.0
    elif observation == "v3":
        offset[1], col1 = 0.5, 2.0
    else:
        raise ValueError(f"observation {observation!r}: expected 'v1', 'v2' or 'v3'")
    scale = [1.0, col1, 4.0, 4.0, 1.0 / 8.0, 4.0, 4.0, 4.0, 4.0]
    return offset, scale


class MaskedAttention(nn.Module):
    """Multi-head dot-product attention of member 0 (the centre) over its neighborhood."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        assert dim % heads == 0
        self.heads, self.dk = heads, dim // heads
        self.q = nn.Linear(dim, dim)
        self.k = nn.Linear(dim, dim)
        self.v = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)

    def forward(self, x, mask):
        # x [B, K, D], mask [B, K] (float, 1 = member)
        b, k, d = x.shape
        q = self.q(x[:, 0:1, :]).reshape(b, 1, self.heads, self.dk).transpose(1, 2)  # [B,M,1,dk]
        kk = self.k(x).reshape(b, k, self.heads, self.dk).transpose(1, 2)  # [B,M,K,dk]
        v = self.v(x).reshape(b, k, self.heads, self.dk).transpose(1, 2)  # [B,M,K,dk]
        scores = torch.matmul(q, kk.transpose(2, 3)) * (1.0 / self.dk ** 0.5)  # [B,M,1,K]
        scores = scores + ((mask - 1.0) * 1e9).reshape(b, 1, 1, k)
        att = torch.softmax(scores, dim=-1)
        o = torch.matmul(att, v).reshape(b, d)  # [B,M,1,dk] -> [B, D]
        return torch.relu(self.out(o)) + x[:, 0, :]


def mask_codes(mask):
    """A neighbourhood mask's codes (``Randomizer.mask``) -> (member, latent arrived, age).

    Code 0 is no member; a member's code is ``1 + 2 * age + missed``: ``age`` the decisions
    since its phase-1 message was last heard (0: this decision; only with ``[model]
    message_age``), ``missed`` 1 when its phase-2 latent did not arrive. A plain 0/1 mask is
    fresh members whose latents all arrived."""
    code = torch.round(mask)
    member = code > 0.5
    arrived = member & (torch.remainder(code, 2.0) > 0.5)
    age = torch.where(member, torch.div(code - 1.0, 2.0, rounding_mode="floor"), torch.zeros_like(code))
    return member.to(mask.dtype), arrived.to(mask.dtype), age


def mask_code(member, missed, age):
    """The inverse of :func:`mask_codes` (numpy or torch, elementwise)."""
    return member * (1 + 2 * age + missed)


class Encoder(nn.Module):
    """Node encoder + first attention layer: (features [B,K,9] raw, mask [B,K]) -> h1 [B,H].

    With ``message_age`` (the largest age kept, in decisions; 0: off) it also reads each
    member's message age ``age [B,K]`` (decisions since the member's features were heard;
    0 for the node itself, a target and padding), divided by ``message_age``, as one more
    input of the first layer: the onboard runtime keeps a member it missed this decision
    with the features it last heard, up to ``message_age`` decisions old."""

    def __init__(self, n_agents: int, hidden: int, heads: int, observation: str = "v1", relative_tiebreak: bool = False,
                 message_age: int = 0):
        super().__init__()
        if relative_tiebreak and observation != "v3":
            raise ValueError(f"relative_tiebreak needs observation v3 (the tie-break column), not {observation!r}")
        if message_age < 0:
            raise ValueError(f"message_age = {message_age}: expected 0 (off) or the largest age kept, in decisions")
        self.norm = Normalizer(*normalization_for(n_agents, observation))
        self.relative_tiebreak = relative_tiebreak
        self.message_age = int(message_age)
        extra = 6 + (1 if relative_tiebreak else 0) + (1 if message_age else 0)
        self.embed = nn.Sequential(nn.Linear(NODE_FEATURES + extra, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.att = MaskedAttention(hidden, heads)

    def forward(self, feats, mask, age=None):
        return self.forward_normalized(self.norm(feats), mask, age)

    def forward_normalized(self, x, mask, age=None):
        """What ``encoder.onnx`` computes: the runtime applies the manifest's normalization
        (to the features; the age is divided by ``message_age`` here)."""
        # Geometry the attention would otherwise have to discover: each member's position
        # relative to the centre node, and each member's vectors to T1 and T2.
        rel = x[:, :, XY] - x[:, 0:1, XY]
        d1 = x[:, :, 5:7] - x[:, :, XY]
        d2 = x[:, :, 7:9] - x[:, :, XY]
        parts = [x, rel, d1, d2]
        if self.relative_tiebreak:
            # v3: each member's tie-break relative to the centre's: its sign says which of two
            # co-located agents is the lower one, which the attention would otherwise have to
            # work out from a product of the two.
            parts.append(x[:, :, 1:2] - x[:, 0:1, 1:2])
        if self.message_age:
            a = age if age is not None else torch.zeros_like(mask)
            parts.append((a / float(self.message_age)).unsqueeze(-1))
        e = self.embed(torch.cat(parts, dim=-1))
        return self.att(e, mask)


class AgentCore(nn.Module):
    """Second attention layer + LSTM cell + dueling head.

    (latents [B,K,H] of self then neighbors, mask [B,K], h [B,L], c [B,L]) -> (q [B,9], h', c')
    """

    def __init__(self, hidden: int, heads: int, lstm: int):
        super().__init__()
        self.att = MaskedAttention(hidden, heads)
        self.lstm_x = nn.Linear(2 * hidden, 4 * lstm)
        self.lstm_h = nn.Linear(lstm, 4 * lstm, bias=False)
        self.lstm = lstm
        self.value = nn.Sequential(nn.Linear(lstm, hidden), nn.ReLU(), nn.Linear(hidden, 1))
        self.adv = nn.Sequential(nn.Linear(lstm, hidden), nn.ReLU(), nn.Linear(hidden, N_ACTIONS))

    def features(self, latents, mask):
        """The non-recurrent part: [B,K,H] -> [B, 2H]."""
        h2 = self.att(latents, mask)
        return torch.cat([latents[:, 0, :], h2], dim=-1)

    def cell(self, x, h, c):
        g = self.lstm_x(x) + self.lstm_h(h)
        L = self.lstm
        i = torch.sigmoid(g[:, 0:L])
        f = torch.sigmoid(g[:, L:2 * L])
        gg = torch.tanh(g[:, 2 * L:3 * L])
        o = torch.sigmoid(g[:, 3 * L:4 * L])
        c2 = f * c + i * gg
        h2 = o * torch.tanh(c2)
        return h2, c2

    def head(self, h):
        a = self.adv(h)
        return self.value(h) + a - a.mean(dim=-1, keepdim=True)

    def forward(self, latents, mask, h, c):
        h2, c2 = self.cell(self.features(latents, mask), h, c)
        return self.head(h2), h2, c2


def model_of(cfg: dict, n_agents: int) -> "DGN":
    """The network ``[model]`` and ``[task] observation`` describe (``n_agents``: v1's id scale)."""
    m = cfg["model"]
    return DGN(n_agents, m["hidden"], m["heads"], m["lstm"], observation=cfg["task"].get("observation", "v1"),
               relative_tiebreak=bool(m.get("relative_tiebreak", False)), message_age=int(m.get("message_age", 0)))


class DGN(nn.Module):
    """Both parts, with the batched graph forward used in training and acting.

    Nothing in the network depends on the number of agents: the graph inputs carry it
    (``V = N + 2`` nodes, agents first), so one model runs any swarm size. ``n_agents`` only
    sets observation v1's id normalization (and is the default size for v1 bundles).
    """

    def __init__(self, n_agents: int, hidden: int = 64, heads: int = 4, lstm: int = 64, observation: str = "v1",
                 relative_tiebreak: bool = False, message_age: int = 0):
        super().__init__()
        self.n_agents, self.hidden, self.heads, self.lstm_size = n_agents, hidden, heads, lstm
        self.observation = observation
        self.encoder = Encoder(n_agents, hidden, heads, observation, relative_tiebreak, message_age)
        self.agent = AgentCore(hidden, heads, lstm)

    def step_features(self, feats, neighbors, mask, past=None):
        """Per-agent LSTM inputs for a batch of graph observations.

        feats [B,V,9] raw, neighbors [B,V,K] long, mask [B,V,K] float -> [B, N, 2H].
        Every node's h1 comes from its own neighborhood; agents then attend over their
        neighbors' h1 (decentralized: the same values a radio link would carry).

        ``mask`` is 0/1, or with ``[randomization] member_drop`` the codes of
        :func:`mask_codes`: a member whose latent did not arrive is in the encoder's slots but
        masked out of the second layer (as the onboard runtime's ``decide`` drops it), and a
        member of age ``a > 0`` enters the encoder with its features of ``a`` decisions ago,
        ``past[:, a - 1]`` (``past [B,A,V,9]``, the previous decisions' features, newest first).
        """
        member, arrived, age = mask_codes(mask)
        bidx = torch.arange(neighbors.shape[0], device=feats.device).reshape(-1, 1, 1)
        nb_feats = feats[bidx, neighbors]  # [B,V,K,9]
        if past is not None and past.shape[1] > 0:
            old = past[bidx, (age.long() - 1).clamp(0, past.shape[1] - 1), neighbors]
            nb_feats = torch.where((age > 0.5).unsqueeze(-1), old, nb_feats)
        return self.slot_features(nb_feats, neighbors, member, arrived, age)

    def slot_features(self, nb_feats, neighbors, member, arrived, age):
        """:meth:`step_features` from each slot's features ``nb_feats [B,V,K,9]``."""
        b, v, k = neighbors.shape
        n = v - 2
        bidx = torch.arange(b, device=nb_feats.device).reshape(b, 1, 1)
        h1 = self.encoder(nb_feats.reshape(b * v, k, NODE_FEATURES), member.reshape(b * v, k),
                          age.reshape(b * v, k)).reshape(b, v, -1)
        nb_lat = h1[bidx, neighbors[:, :n, :]]  # [B,N,K,H]
        x = self.agent.features(nb_lat.reshape(b * n, k, -1), arrived[:, :n, :].reshape(b * n, k))
        return x.reshape(b, n, -1)

    def initial_state(self, batch: int, device=None):
        """Zero LSTM states for ``batch`` agents, on ``device`` (default: the network's)."""
        z = torch.zeros(batch, self.lstm_size, device=device if device is not None else self.agent.lstm_x.weight.device)
        return z, z.clone()

    def unroll(self, feats, neighbors, mask, state=None):
        """Q-values for sequences: feats [B,T,V,9], neighbors [B,T,V,K], mask [B,T,V,K]
        -> q [B,T,N,9] (LSTM from ``state`` or zeros at t = 0)."""
        b, t, v, k = neighbors.shape
        n = v - 2
        member, arrived, age = mask_codes(mask)
        # Each slot's features from its own decision, ``age`` decisions back in the sequence.
        bidx = torch.arange(b, device=feats.device).reshape(b, 1, 1, 1)
        src = (torch.arange(t, device=feats.device).reshape(1, t, 1, 1) - age.long()).clamp(min=0)
        nb_feats = feats[bidx, src, neighbors]  # [B,T,V,K,9]
        x = self.slot_features(nb_feats.reshape(b * t, v, k, -1), neighbors.reshape(b * t, v, k),
                               member.reshape(b * t, v, k), arrived.reshape(b * t, v, k), age.reshape(b * t, v, k))
        x = x.reshape(b, t, n, -1)
        h, c = state if state is not None else self.initial_state(b * n, feats.device)
        # torch's fused LSTM computes exactly AgentCore.cell (same gate order i, f, g, o), much
        # faster than a Python loop; the exported model keeps the explicit cell.
        a = self.agent
        seq = x.transpose(1, 2).reshape(b * n, t, -1)
        weights = [a.lstm_x.weight, a.lstm_h.weight, a.lstm_x.bias, torch.zeros_like(a.lstm_x.bias)]
        hs, h, c = torch.lstm(seq, (h.unsqueeze(0), c.unsqueeze(0)), weights, True, 1, 0.0, self.training, False, True)
        h, c = h[0], c[0]
        hs = hs.reshape(b, n, t, -1).transpose(1, 2)  # [B,T,N,L]
        q = self.agent.head(hs.reshape(b * t * n, -1)).reshape(b, t, n, N_ACTIONS)
        return q, (h, c)

    def act_step(self, feats, neighbors, mask, state, past=None):
        """One decision for a batch of envs: -> q [B,N,9], new state (each [B*N, L]).
        ``past``: :meth:`step_features`'s, for masks with ages."""
        b, n = feats.shape[0], feats.shape[1] - 2
        x = self.step_features(feats, neighbors, mask, past).reshape(b * n, -1)
        h, c = self.agent.cell(x, *state)
        return self.agent.head(h).reshape(b, n, N_ACTIONS), (h, c)

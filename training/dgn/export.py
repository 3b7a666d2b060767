"""Export a checkpoint as a policy bundle: ONNX models, manifest, golden vectors.

    python -m dgn.export --checkpoint RUN/best.pt --out policies/dgn [--run-dir RUN]

Bundle (format version 1, read by crates/dgn-runtime; ``observation`` says the node-feature
layout, v1 or the size-free v2 or v3, and ``swarm_sizes`` the agent counts it covers):
- ``encoder.onnx``: ``features [1,K,9]`` (normalized as the manifest says), ``mask [1,K]``
  -> ``latent [1,H]``. Every node (agents and targets) runs it on its own neighborhood. A
  network trained with ``[model] message_age = A`` has a third input ``age [1,K]`` (each
  member's message age in decisions, raw) and the manifest says ``"message_age": {"max": A}``.
- ``agent.onnx``: ``latents [1,K,H]`` (self first, then neighbors), ``mask [1,K]``,
  ``h [1,L]``, ``c [1,L]`` -> ``q [1,9]``, ``h_out [1,L]``, ``c_out [1,L]``.
- ``manifest.json``: format, feature layout and normalization, K, action map, the task it was
  trained for (comm range, step), training config, seed, commit, demonstrations used.
- ``golden.json``: inputs and PyTorch outputs of both models, and a greedy episode prefix.
- with ``--co-located-within W``, the manifest's ``action_selection`` is
  ``{"rule": "co_located_rank", "within": W}`` (crates/dgn-runtime ``select``: an agent with
  ``r`` agents within ``W`` of it before it in tie-break order takes its ``r``-th best
  action); without it the runtime takes the argmax, unless the run trained with the ranks
  (``[model] co_located_within``), whose distance is then written. Given without
  ``--checkpoint``, it is only recorded in OUT's manifest.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess

import numpy as np
import torch
from torch import nn

import bridging_py as bp

from .config import neighborhood_of, observation_of, task_sizes
from .device import to_t
from .episodes import co_located_within as co_located_within_of
from .lookahead import teaches
from .model import DGN, N_ACTIONS, NODE_FEATURES, model_of, normalization_for

FORMAT = "swarmctl-dgn"
FORMAT_VERSION = 1
OPSET = 17
GOLDEN_EPISODE_STEPS = 40


def git_commit() -> str:
    """The commit the bundle was exported from (the manifest's provenance), or "unknown"."""
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, check=True).stdout.strip()
    except Exception:
        return "unknown"


class EncoderExport(nn.Module):
    def __init__(self, m: DGN):
        super().__init__()
        self.enc = m.encoder

    def forward(self, features, mask, age=None):
        return self.enc.forward_normalized(features, mask, age)


class AgentExport(nn.Module):
    def __init__(self, m: DGN):
        super().__init__()
        self.agent = m.agent

    def forward(self, latents, mask, h, c):
        return self.agent(latents, mask, h, c)


def rounded(a) -> list:
    return np.asarray(a, dtype=np.float64).round(8).tolist()


def golden_vectors(model: DGN, k: int, n: int, seed: int = 4242, observation: str = "v1") -> dict:
    """Real inputs from a greedy episode, with the batched PyTorch model's outputs."""
    offset, scale = normalization_for(model.n_agents, observation)
    offset, scale = np.array(offset, np.float32), np.array(scale, np.float32)
    env = bp.VecEnv(1, n_agents=n, neighborhood_size=k, observation=observation)
    scenario = bp.derive_seed(seed, 0, 0)
    obs = env.reset([scenario])
    state = model.initial_state(n)
    encoder_cases, agent_cases, steps = [], [], []
    with torch.no_grad():
        for t in range(GOLDEN_EPISODE_STEPS):
            ft, nb, mk = to_t(obs.features, obs.neighbors, obs.mask)
            # Per-node calls, as the runtime makes them (padding: zero features / latents).
            if t in (0, 10, 25, 39):
                lat = []
                for v in range(n + 2):
                    m = obs.mask[0, v].astype(np.float32)
                    raw = obs.features[0][obs.neighbors[0, v]] * m[:, None]
                    norm = ((raw - offset) * scale) * m[:, None]
                    out = model.encoder.forward_normalized(torch.from_numpy(norm[None]).float(), torch.from_numpy(m[None]))
                    lat.append(out[0].numpy())
                    encoder_cases.append({"raw_features": rounded(raw), "mask": m.tolist(), "latent": rounded(out[0])})
                    if model.encoder.message_age and v < n:
                        # The same neighborhood with its members' messages of every age up to
                        # the largest (the node itself stays fresh).
                        age = np.where(m > 0, np.arange(k) % (model.encoder.message_age + 1), 0).astype(np.float32)
                        age[0] = 0.0
                        out = model.encoder.forward_normalized(torch.from_numpy(norm[None]).float(), torch.from_numpy(m[None]),
                                                               torch.from_numpy(age[None]))
                        encoder_cases.append({"raw_features": rounded(raw), "mask": m.tolist(), "age": age.tolist(),
                                              "latent": rounded(out[0])})
                for i in range(n):
                    m = obs.mask[0, i].astype(np.float32)
                    L = np.stack([lat[u] for u in obs.neighbors[0, i]]) * m[:, None]
                    h, c = state[0][i:i + 1], state[1][i:i + 1]
                    q, h2, c2 = model.agent(torch.from_numpy(L[None]).float(), torch.from_numpy(m[None]), h, c)
                    agent_cases.append({"latents": rounded(L), "mask": m.tolist(), "h": rounded(h[0]), "c": rounded(c[0]),
                                        "q": rounded(q[0]), "h_out": rounded(h2[0]), "c_out": rounded(c2[0])})
            q, state = model.act_step(ft, nb, mk, state)
            a = q.argmax(-1).numpy()
            steps.append({"t": t, "q": rounded(q[0]), "actions": a[0].tolist()})
            obs = env.step(a).obs
    return {"tolerance": 1e-4, "encoder": encoder_cases, "agent": agent_cases,
            "episode": {"n_agents": n, "env_seed": scenario, "note": "Env::new(TaskConfig::paper(n), env_seed); greedy actions",
                        "steps": steps}}


def action_selection(within: float | None, step: float) -> dict | None:
    """The manifest's ``action_selection`` for ``--co-located-within`` (None: the argmax)."""
    if within is None:
        return None
    if not (0.0 < within <= step):
        raise SystemExit(f"--co-located-within {within}: needs a distance in map units above 0 and at most the task's step {step}")
    return {"rule": "co_located_rank", "within": within}


def export_bundle(checkpoint: str, out: str, run_dir: str | None = None, config_path: str | None = None,
                  evaluation: dict | None = None, agents_range: tuple[int, int] | None = None,
                  co_located_within: float | None = None) -> str:
    """``agents_range``: the swarm sizes the manifest states the bundle covers (default: the
    sizes it was trained on); widen it only to sizes it was validated on.
    ``co_located_within``: the manifest's co-located rank selection (module docs)."""
    ck = torch.load(checkpoint, weights_only=False, map_location="cpu")
    cfg = ck["cfg"]
    sizes = task_sizes(cfg)
    n = sizes[0]
    observation = observation_of(cfg)
    mc = cfg["model"]
    model = model_of(cfg, n)
    model.load_state_dict(ck["online"])
    model.eval()
    k, H, L = neighborhood_of(cfg), mc["hidden"], mc["lstm"]
    lo, hi = agents_range if agents_range is not None else (min(sizes), max(sizes))
    os.makedirs(out, exist_ok=True)
    f = torch.zeros(1, k, NODE_FEATURES)
    m = torch.ones(1, k)
    aged = model.encoder.message_age > 0
    enc_in, enc_names = ((f, m, torch.zeros(1, k)), ["features", "mask", "age"]) if aged else ((f, m), ["features", "mask"])
    torch.onnx.export(EncoderExport(model), enc_in, os.path.join(out, "encoder.onnx"), input_names=enc_names,
                      output_names=["latent"], opset_version=OPSET, dynamo=False)
    lat, h, c = torch.zeros(1, k, H), torch.zeros(1, L), torch.zeros(1, L)
    torch.onnx.export(AgentExport(model), (lat, m, h, c), os.path.join(out, "agent.onnx"),
                      input_names=["latents", "mask", "h", "c"], output_names=["q", "h_out", "c_out"], opset_version=OPSET,
                      dynamo=False)
    env = bp.VecEnv(1, n_agents=n)
    task = env.config
    offset, scale = normalization_for(n, observation)
    demo = cfg.get("demonstrations", {})
    im = cfg.get("imitation")
    teacher = ("the centralized relay heuristic (bridging::heuristic::RelayHeuristic) with a one-step lookahead "
               "over the targets' walk at up to 3 agents (dgn.lookahead), the relay heuristic itself above"
               if teaches(im) else "the centralized relay heuristic (bridging::heuristic::RelayHeuristic)")
    imitation = (f"imitation (DAgger) of {teacher}: "
                 f"every decision labelled with its action for the true state, the agents executing it with a "
                 f"probability decaying {im['beta_start']} -> {im['beta_end']} over {im['beta_decay_rounds']} rounds and the "
                 f"network's greedy action otherwise; cross-entropy of the action scores against the labels; no "
                 f"reinforcement learning") if im else None
    method = ("demonstration-assisted (imitation of the centralized heuristic)" if im
              else "demonstration-assisted" if demo.get("episodes", 0) > 0 else "pure RL (no demonstrations)")
    names = list({"v1": bp.FEATURE_NAMES, "v2": bp.FEATURE_NAMES_V2, "v3": bp.FEATURE_NAMES_V3}[observation])
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "name": "dgn",
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "observation": observation,
        "swarm_sizes": {"agents": {"min": lo, "max": hi}, "targets": {"min": 2, "max": 2},
                        "trained_on": sizes,
                        "note": "the runtime refuses other sizes unless --allow-untrained-size"},
        "node_features": {
            "names": names,
            "normalization": "normalized[j] = (raw[j] - offset[j]) * scale[j]; padding slots are all zeros",
            "offset": offset,
            "scale": scale,
        },
        "neighborhood": {"size": k, "order": "self first, then neighbors in ascending node order",
                         "overflow": "keep self and the size-1 nearest neighbors (ties: lower node index)"},
        "actions": {"count": N_ACTIONS, "encoding": "index = 3*ix + iy, ix/iy in {0: backward, 1: hold, 2: forward}",
                    "hold": 4, "signs": [[i // 3 - 1, i % 3 - 1] for i in range(N_ACTIONS)]},
        "task": {"n_agents": n, "comm_range": task["comm_range"], "step": task["step"],
                 "episode_steps": task["episode_steps"], "diagonal": task["diagonal"]},
        "models": {
            "encoder": {"file": "encoder.onnx", "opset": OPSET,
                        "inputs": [{"name": "features", "shape": [1, k, NODE_FEATURES]}, {"name": "mask", "shape": [1, k]}]
                        + ([{"name": "age", "shape": [1, k]}] if aged else []),
                        "outputs": [{"name": "latent", "shape": [1, H]}]},
            "agent": {"file": "agent.onnx", "opset": OPSET,
                      "inputs": [{"name": "latents", "shape": [1, k, H]}, {"name": "mask", "shape": [1, k]},
                                 {"name": "h", "shape": [1, L]}, {"name": "c", "shape": [1, L]}],
                      "outputs": [{"name": "q", "shape": [1, N_ACTIONS]}, {"name": "h_out", "shape": [1, L]},
                                  {"name": "c_out", "shape": [1, L]}]},
        },
        "recurrent_state": {"size": L, "initial": "zeros", "reset": "every episode", "per": "agent"},
        "training": {
            "command": f"python -m {'dgn.imitate' if imitation else 'dgn.train'} --config {os.path.relpath(config_path) if config_path else '?'} --seed {ck['seed']} --run-dir RUN --export OUT",
            "seed": ck["seed"], "config": cfg, "git_commit": git_commit(),
            "episodes": ck.get("episodes"), "updates": ck.get("updates"), "minutes": ck.get("minutes"),
            "validation": ck.get("validation"), "validation_sizes": ck.get("validation_sizes"),
            "randomization": cfg.get("randomization", "none"),
            "method": method,
            "demonstrations": imitation if imitation else (f"{demo.get('episodes')} episodes of the centralized relay heuristic (bridging::heuristic::RelayHeuristic), "
                               f"{demo.get('pretrain_updates')} pretraining updates on them, then a share of each batch "
                               f"decaying {demo.get('ratio_start')} -> {demo.get('ratio_end')}; supervised loss on the demonstrated "
                               f"actions: {demo.get('loss', 'margin')} (weight {demo.get('weight')}) added to the TD loss") if demo.get("episodes", 0) > 0 else "none",
            "torch": torch.__version__, "python": platform.python_version(),
        },
    }
    if im and im.get("init_from"):
        manifest["training"]["warm_start"] = (
            f"started from the network of {im['init_from']} (relative to the config), its first-layer weights on "
            f"feature columns {im.get('init_reset_columns', [])} set to zero; that network's own training is not in "
            f"the episodes and minutes above")
    if aged:
        manifest["message_age"] = {
            "max": model.encoder.message_age,
            "input": "encoder input age [1,K]: per slot, the decisions since that member's features were heard "
                     "(0: this decision, the node itself, a target, padding); divided by max inside the model",
            "onboard": "an agent keeps a member it did not hear this decision, with the features it last heard, "
                       "while they are at most max decisions old; the ground station gives 0"}
    if evaluation is not None:
        manifest["evaluation"] = evaluation
    if co_located_within is None:
        co_located_within = co_located_within_of(cfg)  # a run that trained with the ranks exports them
    selection = action_selection(co_located_within, task["step"])
    if selection is not None:
        manifest["action_selection"] = selection
    golden = golden_vectors(model, k, min(max(sizes), 10), observation=observation)
    with open(os.path.join(out, "manifest.json"), "w") as fo:
        json.dump(manifest, fo, indent=2)
        fo.write("\n")
    with open(os.path.join(out, "golden.json"), "w") as fo:
        json.dump(golden, fo)
    if run_dir and os.path.exists(os.path.join(run_dir, "learning_curve.png")):
        shutil.copy(os.path.join(run_dir, "learning_curve.png"), os.path.join(out, "learning_curve.png"))
    print(f"bundle written to {out}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", help="the checkpoint to export (RUN/best.pt)")
    ap.add_argument("--out", required=True, help="the bundle directory")
    ap.add_argument("--run-dir", default=None)
    ap.add_argument("--config", default=None)
    ap.add_argument("--agents-range", default=None, metavar="MIN-MAX",
                    help="swarm sizes the manifest covers (default: the trained sizes); only sizes it was validated on")
    ap.add_argument("--attach-evaluation", default=None, metavar="JSON",
                    help="only record this evaluation (eval_bundle --json output) in OUT's manifest")
    ap.add_argument("--attach-selection", default=None, metavar="TEXT",
                    help="only record in OUT's manifest (training.selection) which runs the bundle was chosen from "
                         "and by what rule")
    ap.add_argument("--co-located-within", type=float, default=None, metavar="W",
                    help="the runtime's co-located rank selection within W map units (module docs); without "
                         "--checkpoint, only recorded in OUT's manifest")
    args = ap.parse_args(argv)
    if args.attach_evaluation or args.attach_selection or (args.co_located_within is not None and not args.checkpoint):
        path = os.path.join(args.out, "manifest.json")
        with open(path) as f:
            manifest = json.load(f)
        if args.attach_evaluation:
            with open(args.attach_evaluation) as f:
                manifest["evaluation"] = json.load(f)
        if args.attach_selection:
            manifest["training"]["selection"] = args.attach_selection
        if args.co_located_within is not None:
            manifest["action_selection"] = action_selection(args.co_located_within, manifest["task"]["step"])
        with open(path, "w") as f:
            json.dump(manifest, f, indent=2)
            f.write("\n")
        print(f"manifest updated: {path}")
        return
    if not args.checkpoint:
        ap.error("--checkpoint is required")
    rng = tuple(int(x) for x in args.agents_range.split("-")) if args.agents_range else None
    export_bundle(args.checkpoint, args.out, run_dir=args.run_dir, config_path=args.config, agents_range=rng,
                  co_located_within=args.co_located_within)


if __name__ == "__main__":
    main()

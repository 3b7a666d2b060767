"""Training methods side by side over seeds: the figures and curve of training/README.md
"Pure RL against demonstration-assisted".

    python -m dgn.compare --group "pure RL=runs/rl-s1,runs/rl-s2,runs/rl-s3" \\
        --group "demonstration-assisted=runs/imitate-s2,runs/imitate-s3,runs/imitate-s4" \\
        [--sizes 3 5 10 30] [--seed 0] [--scenarios 100] [--plot OUT.png [--max-episodes N]]

Each run's ``best.pt`` is played greedily on the protocol's scenarios (scenario i =
derive_seed(seed, i, 0), seed 0 being ``swarmctl eval``'s default, so these are its figures for
the exported bundle) at every size; a row per run (with the validation score ``best.pt`` was
chosen by), then per group the mean ± sample std over its seeds. ``--plot`` draws each run's validation curve (its ``metrics.jsonl``) against training
episodes, one panel per validation size.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import torch

from .model import model_of
from .train import evaluate


def parse_group(text: str) -> tuple[str, list[str]]:
    name, sep, runs = text.partition("=")
    dirs = [r.strip() for r in runs.split(",") if r.strip()]
    if not sep or not name.strip() or not dirs:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=RUN_DIR[,RUN_DIR...]")
    return name.strip(), dirs


def protocol_figures(run_dir: str, sizes: list[int], seed: int, scenarios: int) -> dict:
    ck = torch.load(os.path.join(run_dir, "best.pt"), weights_only=False, map_location="cpu")
    model = model_of(ck["cfg"], 3)
    model.load_state_dict(ck["online"])
    model.eval()
    with torch.no_grad():
        cov = {n: evaluate(model, seed, scenarios, n, ck["cfg"])["coverage_pct"] for n in sizes}
    return {"seed": ck.get("seed"), "minutes": ck.get("minutes"), "episodes": ck.get("episodes"), "score": ck.get("score"),
            "coverage": cov}


def mean_std(xs: list[float]) -> str:
    a = np.asarray(xs, float)
    return f"{a.mean():.2f} ± {a.std(ddof=1):.2f}" if len(a) > 1 else f"{a.mean():.2f}"


def plot(groups: list[tuple[str, list[str]]], sizes: list[int], out: str, max_episodes: int | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(sizes), figsize=(4 * len(sizes), 3.6), squeeze=False)
    for g, (name, dirs) in enumerate(groups):
        for i, run_dir in enumerate(dirs):
            evals = [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl"))]
            evals = [r for r in evals if r["kind"] == "eval" and "sizes" in r
                     and (max_episodes is None or r["episodes"] <= max_episodes)]
            for ax, n in zip(axes[0], sizes):
                pts = [(r["episodes"], r["sizes"][str(n)]) for r in evals if str(n) in r["sizes"]]
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", ms=2, lw=1, color=f"C{g}",
                        alpha=0.8, label=name if i == 0 else None)
    for ax, n in zip(axes[0], sizes):
        if n == 3:
            ax.axhline(63.88, color="gray", ls="--", lw=0.8, label="paper's DGN (63.88 %)")
        ax.set_title(f"{n} agents")
        ax.set_xlabel("training episodes")
        ax.set_ylabel("greedy coverage on validation (%)")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("DGN: one line per training seed (greedy, validation scenarios)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--group", type=parse_group, action="append", required=True, metavar="NAME=RUN,RUN,...")
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 5, 10, 30])
    ap.add_argument("--seed", type=int, default=0, help="protocol seed (swarmctl eval's default: 0)")
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--plot", default=None, help="write the validation curves of every run here")
    ap.add_argument("--max-episodes", type=int, default=None,
                    help="draw the curves up to this many training episodes (a run that went on past the budget)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    for _, dirs in args.group:
        for d in dirs:
            if not os.path.exists(os.path.join(d, "best.pt")):
                ap.error(f"{d}: no best.pt (is it a run directory of dgn.train or dgn.imitate?)")
    head = " | ".join(f"{n} agents" for n in args.sizes)
    print(f"protocol seed {args.seed}, {args.scenarios} scenarios per size, greedy; best.pt of each run\n")
    print(f"| method | training seed | best.pt at episode | at minute | its validation score | {head} |")
    print("|---" * (5 + len(args.sizes)) + "|")
    summary = []
    for name, dirs in args.group:
        rows = [protocol_figures(d, args.sizes, args.seed, args.scenarios) for d in dirs]
        for r in rows:
            cells = " | ".join(f"{r['coverage'][n]:.2f}" for n in args.sizes)
            score = f"{r['score']:+.2f}" if r["score"] is not None else "?"
            print(f"| {name} | {r['seed']} | {r['episodes']} | {r['minutes']:.1f} | {score} | {cells} |", flush=True)
        summary.append((name, len(rows), {n: mean_std([r["coverage"][n] for r in rows]) for n in args.sizes}))
    for name, count, ms in summary:
        print(f"| **{name}, mean ± std of {count} seeds** | | | | | " + " | ".join(ms[n] for n in args.sizes) + " |")
    if args.plot:
        plot(args.group, args.sizes, args.plot, args.max_episodes)
        print(f"\ncurves: {args.plot}")


if __name__ == "__main__":
    main()

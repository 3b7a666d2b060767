"""Learning curve of a run: coverage and return against training episodes.

    python -m dgn.plot RUN_DIR [OUT.png]
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np


def plot_run(run_dir: str, out: str | None = None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train, evals = [], []
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        for line in f:
            r = json.loads(line)
            if r["kind"] == "train":
                train.append(r)
            elif r["kind"] == "eval":
                evals.append(r)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in ((axes[0], "coverage_pct", "time-step coverage (%)"), (axes[1], "return_mean", "episode return")):
        if train:
            x = np.array([r["episodes"] for r in train])
            y = np.array([r[key] for r in train])
            w = max(1, len(y) // 50)
            ys = np.convolve(y, np.ones(w) / w, mode="valid")
            ax.plot(x, y, color="tab:blue", alpha=0.2, lw=0.8)
            ax.plot(x[w - 1:], ys, color="tab:blue", label="training episodes (epsilon-greedy)")
        if evals and key == "coverage_pct" and "sizes" in evals[-1]:
            # Several validation swarm sizes: one greedy curve per size.
            for j, size in enumerate(evals[-1]["sizes"]):
                pts = [(r["episodes"], r["sizes"][size]) for r in evals if size in r.get("sizes", {})]
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", ms=3, color=f"C{j + 1}",
                        label=f"greedy, {size} agents, validation scenarios")
        elif evals:
            ax.plot([r["episodes"] for r in evals], [r[key] for r in evals], "o-", color="tab:orange", ms=3,
                    label="greedy, 100 validation scenarios")
        if key == "coverage_pct":
            ax.axhline(63.88, color="gray", ls="--", lw=0.8, label="paper's DGN (63.88 %)")
        ax.set_xlabel("training episodes")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    sizes = sorted({r.get("n_agents", 3) for r in train}) or [3]
    what = f"{sizes[0]} agents" if len(sizes) == 1 else f"{min(sizes)}-{max(sizes)} agents per episode"
    fig.suptitle(f"DGN on dynamic network bridging ({what})")
    fig.tight_layout()
    out = out or os.path.join(run_dir, "learning_curve.png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    print(plot_run(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None))

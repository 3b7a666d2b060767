"""Reads runs' ``metrics.jsonl``: the median round time of each, whether their recorded
metrics (all but the wall times) and their final weights (``ckpt.pt``) are equal to the first
run's, and the validation coverage per evaluation.

    python bench_ray.py RUN_A RUN_B ...     # the first run is the reference

Used for training/README.md's "Rollout workers on Ray" tables.
"""

import json
import os
import statistics
import sys

TIMES = {"minutes", "round_s"}


def records(run):
    with open(os.path.join(run, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


def weights(run):
    import torch
    return torch.load(os.path.join(run, "ckpt.pt"), weights_only=False, map_location="cpu")["online"]


def same_weights(a, b):
    import torch
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def main(runs):
    ref_w = weights(runs[0])
    ref = [{k: v for k, v in r.items() if k not in TIMES} for r in records(runs[0])]
    print("| run | rounds | median round s | min | max | metrics equal to the first run's | weights equal | validation coverage % per evaluation |")
    print("|---|---|---|---|---|---|---|---|")
    for run in runs:
        recs = records(run)
        rounds = [r["round_s"] for r in recs if r["kind"] == "train"]
        same = [{k: v for k, v in r.items() if k not in TIMES} for r in recs] == ref
        evals = " / ".join(
            ",".join(f"{c:.2f}" for c in r["sizes"].values()) for r in recs if r["kind"] == "eval")
        print(f"| {os.path.basename(run.rstrip('/'))} | {len(rounds)} | {statistics.median(rounds):.2f} | {min(rounds):.2f} | "
              f"{max(rounds):.2f} | {'yes' if same else 'no'} | {'yes' if same_weights(weights(run), ref_w) else 'no'} | {evals} |")


if __name__ == "__main__":
    main(sys.argv[1:])

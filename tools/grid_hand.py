"""Grid search over paper 1 §3.3 (C, F, S, U, N) for both representations: Table 1 and Fig. 4.

    .venv/bin/python tools/grid_hand.py --data data/hand40k.npz --max-train 3000 --epochs 2 \
        --out docs/results/hand_grid.jsonl          # resumable: finished configurations are skipped
    .venv/bin/python tools/grid_hand.py --report --out docs/results/hand_grid.jsonl \
        --png docs/results/hand_fig4.png            # Table 1 (top 10) as markdown + Fig. 4 histograms

All 216 architectures × {binarized, segmented} = 432 runs, visited in a fixed shuffled order that
alternates the representations, so an interrupted run still gives unbiased histograms of both.
Every run trains on the training subjects and is scored on the held-out test subjects.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from teleopd.config import HandConfig
from teleopd.hand.model import count_weights, grid
from teleopd_train.hand import dataset
from teleopd_train.hand.train import TrainBudget, accuracy, predict, train_model

REPS = ("binarized", "segmented")


def plan(seed: int = 0) -> list[tuple[str, object]]:
    """(representation, config) in the visiting order."""
    configs = grid()
    random.Random(seed).shuffle(configs)
    return [(rep, c) for c in configs for rep in REPS]


def run_grid(args: argparse.Namespace) -> None:
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            r = json.loads(line)
            done.add((r["representation"], r["arch"]))
    todo = [(rep, c) for rep, c in plan(args.seed) if (rep, c.label()) not in done]
    if args.limit:
        todo = todo[: args.limit]
    data = {}
    for rep in REPS:
        d = dataset.load(args.data, HandConfig(representation=rep), progress=True)
        train = np.flatnonzero((d["split"] == 0) & d["ok"])
        test = np.flatnonzero((d["split"] == 1) & d["ok"])
        rng = np.random.default_rng(args.seed)
        if args.max_train and len(train) > args.max_train:
            train = np.sort(rng.choice(train, args.max_train, replace=False))
        if args.max_test and len(test) > args.max_test:
            test = np.sort(rng.choice(test, args.max_test, replace=False))
        data[rep] = (d["image"][train], d["label"][train], d["image"][test], d["label"][test],
                     d["kind"][test], [str(k) for k in d["kind_names"]])
    budget = TrainBudget(epochs=args.epochs, batch=args.batch, lr=args.lr, seed=args.seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    for rep, config in tqdm(todo, desc="grid", unit="net"):
        xtr, ytr, xte, yte, kte, names = data[rep]
        t0 = time.perf_counter()
        model = train_model(config, xtr, ytr, budget, progress=False)
        p = predict(model, xte)
        row = {"representation": rep, "arch": config.label(), "config": config.to_dict(),
               "weights": count_weights(model), "accuracy": accuracy(p, yte),
               "thumb_straight": accuracy(p[kte == names.index("thumb_straight")],
                                          yte[kte == names.index("thumb_straight")]),
               "train_samples": len(xtr), "test_samples": len(xte), "budget": dataclasses.asdict(budget),
               "seconds": round(time.perf_counter() - t0, 2)}
        with out.open("a") as f:
            f.write(json.dumps(row) + "\n")


def report(args: argparse.Namespace) -> None:
    rows = [json.loads(line) for line in Path(args.out).read_text().splitlines()]
    by_rep = {rep: [r for r in rows if r["representation"] == rep] for rep in REPS}
    print(f"runs: {', '.join(f'{rep} {len(v)}/216' for rep, v in by_rep.items())}; "
          f"budget {rows[0]['budget']}, train {rows[0]['train_samples']}, test {rows[0]['test_samples']}\n")
    print("| image | C | F | S | U | N | accuracy | thumb-straight | weights |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (-r["accuracy"], r["weights"]))[: args.top]:
        c = r["config"]
        n = tuple(c["n"]) + ((0,) if c["u"] == 1 else ())
        print(f"| {r['representation'][:3]} | {c['c']} | {tuple(c['f'])} | {c['s']} | {c['u']} | {n} | "
              f"{100 * r['accuracy']:.2f}% | {100 * r['thumb_straight']:.2f}% | {r['weights']:,} |")
    print()
    for rep, v in by_rep.items():
        if v:
            a = np.array([r["accuracy"] for r in v]) * 100
            print(f"{rep}: n={len(v)} min {a.min():.2f}% median {np.median(a):.2f}% max {a.max():.2f}%")
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        all_acc = [100 * r["accuracy"] for r in rows]
        bins = np.linspace(np.floor(min(all_acc)), np.ceil(max(all_acc)) + 1e-9, 21)
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
        for ax, rep in zip(axes, REPS):
            acc = [100 * r["accuracy"] for r in by_rep[rep]]
            ax.hist(acc, bins=bins, color="tab:blue" if rep == "binarized" else "tab:orange", edgecolor="k")
            ax.set_title(f"({'b' if rep == 'binarized' else 'a'}) {rep} crops, {len(acc)} architectures")
            ax.set_xlabel("held-out-subject accuracy (%)")
        axes[0].set_ylabel("architectures")
        fig.suptitle("Paper 1 Fig. 4 analog: accuracy over the §3.3 grid (synthetic Kinect, cross-subject)")
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)
        print(f"\nwrote {args.png}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="data/hand40k.npz")
    ap.add_argument("--out", default="docs/results/hand_grid.jsonl")
    ap.add_argument("--max-train", type=int, default=3000)
    ap.add_argument("--max-test", type=int, default=4000)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--limit", type=int, default=0, help="stop after this many runs (0 = all)")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--png", default="")
    ap.add_argument("--top", type=int, default=10)
    args = ap.parse_args(argv)
    if args.report:
        report(args)
    else:
        run_grid(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())

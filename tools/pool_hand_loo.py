"""Pool the two leave-one-out folds of each recipe (crop-weighted) and draw them side by side.

    .venv/bin/python tools/pool_hand_loo.py \
        --recipe "rule 1" docs/results/hand_loo_A.json docs/results/hand_loo_B.json \
        --recipe R1 docs/results/hand_loo_A_r1.json docs/results/hand_loo_B_r1.json \
        --png docs/results/hand_loo_pooled.png

Every JSON is a `tools/eval_hand_loo.py --json` output. Pooled accuracy of a set = correct crops of
both folds over crops of both folds; "shipped" is the compared model of the first recipe's folds
(every fold scores it on the same crops).
"""

from __future__ import annotations

import argparse
import json
import sys

SETS = ("held_out_renderer", "held_out_profile", "held_out_both", "test_subjects")


def pooled(folds: list[dict], who: str) -> dict[str, float]:
    """Crop-weighted accuracy (%) of each set over the folds, for "model" or "compare"."""
    out = {}
    for name in SETS:
        rows = [f["sets"][name][who] for f in folds if name in f["sets"]]
        n = sum(r["crops"] for r in rows)
        out[name] = 100 * sum(r["accuracy"] * r["crops"] for r in rows) / n
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recipe", nargs=3, action="append", required=True, metavar=("NAME", "FOLD_A", "FOLD_B"))
    ap.add_argument("--png", default="")
    args = ap.parse_args(argv)
    table, shipped = {}, None
    for name, a, b in args.recipe:
        folds = [json.loads(open(p).read()) for p in (a, b)]
        table[name] = pooled(folds, "model")
        shipped = shipped or pooled(folds, "compare")
    table["shipped"] = shipped
    print("| set | " + " | ".join(table) + " |")
    print("|---|" + "---|" * len(table))
    for s in SETS:
        print(f"| {s} | " + " | ".join(f"{table[r][s]:.2f} %" for r in table) + " |")
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(max(7.0, 1.4 * len(table) + 1), 4.4))
        width = 0.8 / len(table)
        for i, (name, row) in enumerate(table.items()):
            xs = [k + (i - (len(table) - 1) / 2) * width for k in range(len(SETS))]
            bars = ax.bar(xs, [row[s] for s in SETS], width, label=name)
            ax.bar_label(bars, fmt="%.1f", fontsize=6, rotation=90, padding=2)
        ax.axhline(95, color="k", ls=":", lw=1, label="target 95 %")
        ax.set_xticks(range(len(SETS)), [s.replace("_", " ") for s in SETS], fontsize=8)
        ax.set_ylim(50, 100)
        ax.set_ylabel("per-frame accuracy, pooled over both folds (%)", fontsize=8)
        ax.legend(fontsize=7, ncol=(len(table) + 2) // 2, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())

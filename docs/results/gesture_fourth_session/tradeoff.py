"""Fourth-session chart: every event rule of the replay grid, accuracy on fresh people against events while operating.

    .venv/bin/python docs/results/gesture_fourth_session/tradeoff.py --out docs/results/gesture_rule_tradeoff.png

Fresh people 210–249 (two 20-person grids, 400 gestures) and teleoperation seeds 10–69 (two 30-seed grids,
16.7 min), all with the shipped model. With per-label grids (events_by_label) the right panel counts only
`stop`, the one default-bound action that changes a running arm (it pauses it).
"""
import argparse, json
from pathlib import Path
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

HERE = Path(__file__).parent
KEY = ("threshold", "consecutive", "refractory_s", "settle_frames", "settle_motion")
SHIPPED, CHOSEN = (0.98, 2, 1.5, 1, 0.0015), (0.98, 1, 2.0, 1, 0.0007)


def grid(name):
    d = json.load(open(HERE / name))
    return {tuple(r[k] for k in KEY): r for r in d["grid"]}, d["idle_min"]


ap = argparse.ArgumentParser()
ap.add_argument("--fresh", default="fresh_shipped_grid.json,test_fresh_grid.json")
ap.add_argument("--teleop", default="teleop_shipped_grid3.json,test_teleop_grid3.json")
ap.add_argument("--out", required=True)
args = ap.parse_args()
fresh = [grid(n) for n in args.fresh.split(",")]
teleop = [grid(n) for n in args.teleop.split(",")]
minutes = sum(m for _, m in teleop)
per_label = all("events_by_label" in next(iter(g.values())) for g, _ in teleop)
points = []
for k in fresh[0][0]:
    acc = sum(g[k]["accuracy"] for g, _ in fresh) / len(fresh)
    idle_events = sum(round(g[k]["false_per_min"] * m) for g, m in fresh)
    events = sum(round(g[k]["false_per_min"] * m) for g, m in teleop)
    stops = sum(g[k]["events_by_label"].get("stop", 0) for g, _ in teleop) if per_label else None
    points.append((k, acc, idle_events, events / minutes, None if stops is None else stops / minutes))
fig, axes = plt.subplots(1, 2 if per_label else 1, figsize=(11 if per_label else 6, 4.5), squeeze=False)
for ax, col, xlabel in zip(axes[0], (3, 4), ("all events while operating (per min)", "`stop` events while operating (per min)")):
    for quiet, colour, label in ((True, "tab:blue", "0 idle events"), (False, "tab:gray", "≥ 1 idle event")):
        sel = [p for p in points if (p[2] == 0) == quiet]
        ax.scatter([p[col] for p in sel], [100 * p[1] for p in sel], s=8, alpha=0.5, color=colour, label=label)
    for k, marker, name in ((SHIPPED, "*", "shipped 0.98/2/1.5 s"), (CHOSEN, "D", "re-chosen 0.98/1/2.0 s (not adopted)")):
        p = next(p for p in points if p[0] == k)
        ax.scatter([p[col]], [100 * p[1]], s=120, marker=marker, color="tab:red", edgecolor="black", zorder=3, label=name)
    ax.axhline(90, color="black", ls="--", lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("Levenshtein accuracy, fresh people 210–249 (%)")
    ax.set_ylim(60, 100)
    ax.legend(fontsize=7, loc="lower right")
fig.suptitle("960 event rules of the replay grid, shipped model (dashed: the 90 % target)", fontsize=10)
fig.tight_layout()
fig.savefig(args.out, dpi=110)
best = [p for p in points if p[2] == 0]
for limit in (1.0, 2.0, 3.0, 4.0):
    ok = [p for p in best if p[3] <= limit]
    if ok:
        b = max(ok, key=lambda p: p[1])
        print(f"<= {limit} events/min while operating: best {100 * b[1]:.1f} % with {b[0]} ({b[3]:.2f}/min"
              + (f", stops {b[4]:.2f}/min)" if per_label else ")"))

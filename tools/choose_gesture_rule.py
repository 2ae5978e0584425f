"""Choose the gesture model and event rule by replaying saved traces (docs/results/gesture.md has the procedure).

    .venv/bin/python tools/choose_gesture_rule.py --models shipped,teleop_candidate \
        --gestures 'data/gx/runs/tf.{k}.npz,data/gx/runs/tb.{k}.npz,data/gx/runs/ts.{k}.npz' \
        --teleop 'data/gx/runs/tt.{k}.npz' --max-per-min 0.2 --json data/gx/runs/choice.json

The traces are `tools/eval_gesture_online.py --traces` files; `{k}` is the model's index in that run's
`--model` list (there the k-th model's file is `name.{k}.npz`). Every rule of the replay grid is replayed
on every stream of each set: edits and gestures are pooled over the gesture sets, idle events over their
idle time, events while operating over the teleoperation sets' minutes. `--show` prints named rules
(MODEL:threshold,consecutive,refractory,settle_frames,settle_motion) on the same sets, e.g. a test.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

from eval_gesture_online import grid_rules, load_traces, replay_rule, small_grid_rules  # tools/ is on sys.path
from teleopd.config import GestureConfig
from teleopd.gesture import model as gm
from teleopd.gesture.recognizer import GestureRecognizer
from teleopd_train.gesture.scoring import MISSED, gesture_outcomes, score_stream

PENALTY_PER_EVENT_MIN = 0.02  # accuracy given up per event a minute while operating, when no rule meets both limits
TAIL_S = GestureConfig().window_frames / GestureConfig().sample_hz + 0.5  # as eval_gesture_online.py scores


def _rule(c: GestureConfig) -> tuple:
    return (c.threshold, c.consecutive, c.refractory_s, c.settle_frames, c.settle_motion)


def score_rule(model: gm.MCCNN, cfg: GestureConfig, gesture_traces, teleop_traces) -> dict:
    """One rule's pooled figures: accuracy and idle events on the gesture sets, events while operating."""
    g, _ = replay_rule(model, cfg, gesture_traces, TAIL_S)
    t, labels = replay_rule(model, cfg, teleop_traces, TAIL_S) if teleop_traces else (None, {})
    minutes = sum(d for _, _, d in teleop_traces) / 60
    return {"rule": _rule(cfg), "accuracy": g.accuracy, "edits": g.edit_distance, "gestures": g.true_gestures,
            "idle_events": g.false_triggers, "idle_min": g.idle_s / 60,
            "teleop_events": t.events if t else 0, "teleop_min": minutes,
            "teleop_per_min": (t.events if t else 0) / max(minutes, 1e-9), "teleop_by_label": dict(labels)}


def detail(model: gm.MCCNN, cfg: GestureConfig, gesture_traces, teleop_traces) -> dict:
    """One rule in detail: per-gesture accuracy and confusion (first event of each gesture, or a miss),
    accuracy per stream, idle events and events while operating by label."""
    confusion: Counter = Counter()
    per_stream, idle_by_label, teleop_by_label = [], Counter(), Counter()
    for trace, segs, dur in gesture_traces:
        ev = [(e.label, e.stamp_s) for e in GestureRecognizer(model, cfg).replay(trace)]
        confusion.update(zip((s.label for s in segs), gesture_outcomes(segs, ev, TAIL_S), strict=True))
        sc = score_stream(segs, ev, dur, TAIL_S)
        per_stream.append(sc.accuracy)
        owned = [(s.start_s, s.end_s + TAIL_S) for s in segs]
        idle_by_label.update(label for label, t in ev if not any(a <= t <= b for a, b in owned))
    for trace, _, _ in teleop_traces:
        teleop_by_label.update(e.label for e in GestureRecognizer(model, cfg).replay(trace))
    minutes = sum(d for _, _, d in teleop_traces) / 60
    labels = [c for c in model.classes if c != "stand"]
    per_gesture = {g: {"n": sum(v for (t, _), v in confusion.items() if t == g),
                       "right": confusion[(g, g)]} for g in labels}
    return {"rule": _rule(cfg), "per_gesture": per_gesture,
            "confusion": {g: {o: confusion[(g, o)] for o in [*labels, MISSED]} for g in labels},
            "per_stream_accuracy": per_stream, "idle_events_by_label": dict(idle_by_label),
            "teleop_min": minutes, "teleop_events_by_label": dict(teleop_by_label),
            "teleop_per_min_by_label": {c: teleop_by_label[c] / max(minutes, 1e-9) for c in labels}}


def plot_detail(d: dict, title: str, confusion_path: str, events_path: str) -> None:
    """The online confusion matrix (with misses) and the events per minute while operating, by label, as PNGs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = list(d["confusion"])
    outs = [*labels, MISSED]
    cm = np.array([[d["confusion"][g][o] for o in outs] for g in labels], float)
    norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(6.2, 4.6))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(outs)), [*labels, "missed"], rotation=35, ha="right")
    ax.set_yticks(range(len(labels)), labels)
    for i in range(len(labels)):
        for j in range(len(outs)):
            ax.text(j, i, f"{norm[i, j]:.2f}\n({int(cm[i, j])})", ha="center", va="center", fontsize=7,
                    color="white" if norm[i, j] > 0.5 else "black")
    ax.set_xlabel("first event in the gesture's time")
    ax.set_ylabel("performed gesture")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(confusion_path, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6.2, 3.2))
    rates = [d["teleop_per_min_by_label"][c] for c in labels]
    ax.bar(labels, rates, color="tab:orange")
    ax.axhline(0.2, color="tab:red", ls="--", lw=1, label="0.2 / min, all labels together")
    for i, (c, r) in enumerate(zip(labels, rates, strict=True)):
        ax.text(i, r, f"{d['teleop_events_by_label'].get(c, 0)}", ha="center", va="bottom", fontsize=8)
    ax.set_ylabel("events / min while operating")
    ax.set_title(f"{title}: {sum(d['teleop_events_by_label'].values())} events in {d['teleop_min']:.1f} min of "
                 "arm operation (counts on the bars)", fontsize=8)
    ax.legend(fontsize=7)
    plt.xticks(rotation=15)
    fig.tight_layout()
    fig.savefig(events_path, dpi=110)
    plt.close(fig)


def choose(rows: list[dict], max_per_min: float, min_accuracy: float = 0.95, shipped: str = "shipped") -> dict:
    """The procedure of docs/results/gesture.md: constrain idle and teleoperation events, maximize accuracy."""

    def ties(r):  # fewer teleoperation events, higher threshold, more windows, shorter refractory, less settling, S
        th, cons, refr, sf, _ = r["rule"]
        return (r["teleop_events"], -th, -cons, refr, sf, r["model"] != shipped)

    quiet = [r for r in rows if r["idle_events"] == 0]
    feasible = [r for r in quiet if r["teleop_per_min"] <= max_per_min]
    if feasible:
        return min(feasible, key=lambda r: (-r["accuracy"], *ties(r)))
    accurate = [r for r in quiet if r["accuracy"] >= min_accuracy]
    if accurate:
        return min(accurate, key=ties)
    # neither limit reachable: trade accuracy against events while operating, 2 points per event a minute
    return min(quiet, key=lambda r: (-(r["accuracy"] - PENALTY_PER_EVENT_MIN * r["teleop_per_min"]), *ties(r)))


def show(r: dict) -> str:
    """A row in words."""
    th, cons, refr, sf, sm = r["rule"]
    return (f"{r['model']}: th {th} cons {cons} refr {refr} settle {sf}<{sm}: accuracy "
            f"{100 * r['accuracy']:.1f}% ({r['edits']} edits / {r['gestures']}), idle events {r['idle_events']} "
            f"in {r['idle_min']:.1f} min, operating {r['teleop_events']} in {r['teleop_min']:.1f} min "
            f"({r['teleop_per_min']:.2f}/min) {r['teleop_by_label']}")


def plot(rows: list[dict], chosen: dict, path: str) -> None:
    """Every (model, rule): pooled tuning accuracy against events per minute while operating, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, color in zip(sorted({r["model"] for r in rows}), ("tab:blue", "tab:orange", "tab:green"), strict=False):
        mine = [r for r in rows if r["model"] == name]
        quiet = [r["idle_events"] == 0 for r in mine]
        ax.scatter([r["teleop_per_min"] for r in mine], [100 * r["accuracy"] for r in mine], s=8, alpha=0.5,
                   color=color, marker="o", label=f"{name} (hollow: idle events)",
                   facecolors=[color if q else "none" for q in quiet])
    ax.scatter([chosen["teleop_per_min"]], [100 * chosen["accuracy"]], s=120, marker="*", color="black",
               label="chosen", zorder=3)
    ax.axvline(0.2, color="tab:red", ls="--", lw=1, label="0.2 events/min")
    ax.axhline(95, color="grey", ls=":", lw=1, label="95 %")
    ax.set_xlabel("events per minute while operating the arm (tuning)")
    ax.set_ylabel("Levenshtein accuracy, tuning sets (%)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", required=True, help="names of the models, in their --model order")
    ap.add_argument("--gestures", required=True, help="comma-separated traces of sets with gestures ({k}: model)")
    ap.add_argument("--teleop", default="", help="comma-separated traces of teleoperation sets ({k}: model)")
    ap.add_argument("--max-per-min", type=float, default=0.2)
    ap.add_argument("--show", action="append", default=[], help="MODEL:th,cons,refr,settle_frames,settle_motion")
    ap.add_argument("--no-grid", action="store_true", help="only the --show rules")
    ap.add_argument("--small-grid", action="store_true", help="the 36-rule grid (eval_gesture_online.small_grid_rules)")
    ap.add_argument("--json", default="", help="write every row here")
    ap.add_argument("--plot", default="", help="accuracy against events while operating, every rule (PNG)")
    ap.add_argument("--detail", default="", help="the first --show rule in detail: per-gesture accuracy, confusion, "
                                                 "events by label (JSON); with --detail-plots CONFUSION.png,EVENTS.png")
    ap.add_argument("--detail-plots", default="")
    args = ap.parse_args()
    model = gm.load()  # the replay needs only the class names
    base = GestureConfig()
    rows, shown = [], []
    for k, name in enumerate(args.models.split(",")):
        def load(spec, k=k):
            paths = [p.replace("{k}", str(k)) for p in spec.split(",") if p]
            for p in paths:
                if not Path(p).exists():
                    print(f"  {p}: no such file (the run finished no stream of this set)")
            return [s for p in paths if Path(p).exists() for s in load_traces(p)]

        gestures, teleop = load(args.gestures), load(args.teleop)
        print(f"{name}: {len(gestures)} gesture streams, {len(teleop)} teleoperation streams", flush=True)
        for spec in args.show:
            who, _, rule = spec.rpartition(":")
            if who == name:
                th, cons, refr, sf, sm = rule.split(",")
                c = replace(base, threshold=float(th), consecutive=int(cons), refractory_s=float(refr),
                            settle_frames=int(sf), settle_motion=float(sm))
                shown.append({"model": name, **score_rule(model, c, gestures, teleop)})
                if args.detail and len(shown) == 1:
                    d = {"model": name, **detail(model, c, gestures, teleop)}
                    Path(args.detail).write_text(json.dumps(d, indent=1))
                    print("detail:", json.dumps({k: d[k] for k in ("per_gesture", "idle_events_by_label",
                                                                   "teleop_events_by_label")}))
                    if args.detail_plots:
                        plot_detail(d, f"model {name}, rule {rule}", *args.detail_plots.split(","))
        if not args.no_grid:
            rules = (small_grid_rules if args.small_grid else grid_rules)(base)
            rows += [{"model": name, **score_rule(model, c, gestures, teleop)} for c in rules]
    out: dict = {"shown": shown}
    if rows:
        best = choose(rows, args.max_per_min)
        feasible = sum(r["idle_events"] == 0 and r["teleop_per_min"] <= args.max_per_min for r in rows)
        print(f"{len(rows)} (model, rule) pairs, {feasible} within the idle and teleoperation limits")
        print("chosen:", show(best))
        out.update(chosen=best, feasible=feasible, rows=rows)
        if args.plot:
            plot(rows, best, args.plot)
    for r in shown:
        print("shown: ", show(r))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

"""Online gesture recognition on continuous simulated streams: Levenshtein accuracy, idle triggers, delay.

    .venv/bin/python tools/eval_gesture_online.py --subjects 7,8,9 --gestures 10 --idle-seconds 30
    .venv/bin/python tools/eval_gesture_online.py --scenario gestures --seeds 0-4   # teleopd.sim.scenarios
    .venv/bin/python tools/eval_gesture_online.py --scenario teleop --seeds 0-9     # false triggers while operating

Each subject performs `--gestures` random commands with 1.5–4 s idle gaps, then stands idle for
`--idle-seconds` (a fresh seed: none of these performances was trained on). Every frame goes through
the GestureRecognizer exactly as in the daemon (depth + skeleton + stamp).

--scenario gestures plays the simulator's own `gestures` scenario instead (teleopd.sim.scenarios: the
six gestures in random order with only 0.5–1.0 s of standing between them, a random subject), every
frame at 30 fps through the recognizer with the configured frame_step, followed by the `idle` scenario's
standing (at most its 10 s). --scenario teleop plays `pick_and_place` and `two_people`, where the user
operates the arm (reaches, grasps, carries; a second person walks by) and performs no command: every
event is a false trigger.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from teleopd.config import GestureConfig
from teleopd.gesture import model as gm
from teleopd.gesture.recognizer import GestureRecognizer
from teleopd.gesture.scoring import Segment, score_stream
from teleopd.gesture.streams import FPS, StreamPlan, plan_stream, render_stream
from teleopd.sim import Sensor

EVAL_SEED = 777


def run_stream(rec: GestureRecognizer, plan: StreamPlan, seed: int, step: int, log=None):
    """(events [(label, stamp, confidence)], seconds spent in push, frames) over one rendered stream.

    Only the frames the recognizer uses (every step-th) are rendered and pushed; the recognizer then
    runs with frame_step = 1, which is the same computation at half the rendering cost.
    """
    sensor = Sensor()
    rec.reset()
    events = []
    spent = 0.0
    n = 0
    for f in render_stream(plan, seed, sensor, step=step):
        n += 1
        t0 = time.perf_counter()
        r = rec.push(f.depth, sensor.intrinsics, f.joints, f.stamp_s)
        spent += time.perf_counter() - t0
        if r is not None:
            events.append((r.label, r.stamp_s, r.confidence))
            if log:
                log(f"  {f.stamp_s:7.2f}s event {r.label} ({r.confidence:.2f}); truth now {f.label}")
    return events, spent, n


# --scenario: the simulator scenarios played one after the other per seed
SCENARIO_STREAMS = {"gestures": ("gestures", "idle"), "teleop": ("pick_and_place", "two_people")}


def run_scenario(rec: GestureRecognizer, scenario: str, seed: int, idle_s: float, log=None, drop: float = 0.0,
                 by_arrival: bool = False):
    """Events, segments, duration, push seconds and frames of a --scenario set at 30 fps.

    "gestures": scenario `gestures` then at most 10 s of `idle`; "teleop": `pick_and_place` then
    `two_people`, where no command is performed (every event is a false trigger). The controlling body
    is chosen as the daemon does (`select_body`). drop: each frame is lost before the recognizer with
    this probability (seeded); the recognizer is given each frame's number, or none with by_arrival
    (it then counts the frames that arrive).
    """
    from itertools import islice

    from teleopd.safety import select_body
    from teleopd.sim.scenarios import play

    sensor = Sensor()
    rec.reset()
    events, segs = [], []
    spent, n, cur = 0.0, 0, None
    streams = [islice(play(name, seed, sensor), int(min(idle_s, 10.0) * FPS)) if name == "idle" else play(name, seed, sensor)
               for name in SCENARIO_STREAMS[scenario]]
    lost = np.random.default_rng([seed, 31337]).random(10**6) < drop
    stamp = 0.0
    for stream in streams:
        engaged = None
        for frame, truth, step in stream:
            stamp = n / FPS
            label = truth["gesture"]
            if label != "stand" and (cur is None or cur[0] != label):
                cur = [str(label), stamp, stamp]
                segs.append(cur)
            elif label != "stand":
                cur[2] = stamp
            else:
                cur = None
            body = None if step.skip else select_body(iter(frame.bodies), engaged)
            if body is not None and body != engaged:
                if engaged is not None:
                    rec.reset()  # another user: a motion window never mixes two
                engaged = body
            joints = None if body is None else next(b["joints"] for b in frame.bodies if b["body_id"] == body)
            n += 1
            if lost[n - 1]:
                continue
            t0 = time.perf_counter()
            r = rec.push(frame.depth, sensor.intrinsics, joints, stamp, None if by_arrival else n - 1)
            spent += time.perf_counter() - t0
            if r is not None:
                events.append((r.label, r.stamp_s, r.confidence))
                if log:
                    log(f"  {stamp:7.2f}s event {r.label} ({r.confidence:.2f}); truth now {label}")
        rec.reset()  # the next scenario is a new scene with a new user
    return events, [Segment(*s) for s in segs], n / FPS, spent, n


SETTLE_GRID = [(0, 0.0)] + [(n, level) for n in (1, 2, 3) for level in (0.0007, 0.001, 0.0015)]


def grid(model: gm.MCCNN, cfg: GestureConfig, traces, tail: float) -> list[dict]:
    """Re-score the recorded window probabilities under other event-logic settings (no re-rendering)."""
    rows = []
    for th in (0.6, 0.7, 0.8, 0.9, 0.95, 0.98):
        for cons in (1, 2, 3, 4):
            for refr in (0.8, 1.2, 1.5, 2.0):
                for settle_frames, settle_motion in SETTLE_GRID:
                    c = replace(cfg, threshold=th, consecutive=cons, refractory_s=refr, frame_step=1,
                                settle_frames=settle_frames, settle_motion=settle_motion)
                    total, labels = None, Counter()
                    for trace, segs, dur in traces:
                        r = GestureRecognizer(model, c)
                        ev = [(e.label, e.stamp_s) for e in r.replay(trace)]
                        labels.update(label for label, _ in ev)
                        sc = score_stream(segs, ev, dur, tail)
                        total = sc if total is None else total + sc
                    rows.append({"threshold": th, "consecutive": cons, "refractory_s": refr,
                                 "settle_frames": settle_frames, "settle_motion": settle_motion,
                                 "accuracy": total.accuracy, "false_per_min": total.false_per_min,
                                 "delay_median_s": float(np.median(total.delays_s)) if total.delays_s else None,
                                 "events_by_label": dict(labels)})
    rows.sort(key=lambda r: (-r["accuracy"], r["false_per_min"]))
    for r in rows[:12]:
        print(f"grid: th {r['threshold']:.2f} cons {r['consecutive']} refr {r['refractory_s']:.1f} "
              f"settle {r['settle_frames']}/{r['settle_motion']:.4f}: "
              f"acc {100 * r['accuracy']:.1f}% false/min {r['false_per_min']:.2f} delay {r['delay_median_s']}")
    return rows


def plot_timeline(model: gm.MCCNN, cfg: GestureConfig, trace, segs, path: str) -> None:
    """One stream's window probabilities, motion level and events, with and without settling, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    windows = [w for w in trace if w is not None]
    t = np.array([st for st, _, _ in windows])
    probs = np.stack([p for _, p, _ in windows])
    level = np.array([lv[0] if len(lv) else 0.0 for _, _, lv in windows])
    fig, (ax_p, ax_m) = plt.subplots(2, 1, figsize=(11, 5), sharex=True, height_ratios=(2, 1))
    colors = dict(zip(model.classes, plt.get_cmap("tab10").colors, strict=False))
    for k, name in enumerate(model.classes):
        ax_p.plot(t, probs[:, k], color=colors[name], lw=1.2, label=name)
    for seg in segs:
        ax_p.axvspan(seg.start_s, seg.end_s, color=colors[seg.label], alpha=0.12)
        ax_p.text(0.5 * (seg.start_s + seg.end_s), 1.12, seg.label, ha="center", fontsize=7, color=colors[seg.label])
    for settle, y, marker in ((cfg.settle_frames, 1.04, "v"), (0, -0.08, "^")):
        r = GestureRecognizer(model, replace(cfg, frame_step=1, settle_frames=settle))
        for e in r.replay(trace):
            ax_p.scatter([e.stamp_s], [y], marker=marker, s=40, color=colors[e.label], edgecolor="black", zorder=3)
    ax_p.set_ylim(-0.15, 1.2)
    ax_p.set_ylabel("window probability")
    ax_p.set_title(f"events: ▼ with settling ({cfg.settle_frames} frame < {cfg.settle_motion:g}), ▲ without; "
                   "shaded: the true gesture", fontsize=9)
    ax_p.legend(fontsize=7, ncol=6, loc="lower left", bbox_to_anchor=(0, 1.1))
    ax_m.plot(t, 1e3 * level, color="black", lw=1)
    ax_m.axhline(1e3 * cfg.settle_motion, color="tab:red", ls="--", lw=1, label="settle_motion")
    ax_m.set_ylabel("newest change (×10⁻³)")
    ax_m.set_xlabel("stream time (s)")
    ax_m.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _percent(score) -> str:
    """Levenshtein accuracy as text; it is undefined for a stream without gestures."""
    return f"{100 * score.accuracy:.1f}%" if score.true_gestures else "n/a (no gesture)"


def with_idle_tail(plan: StreamPlan, idle_s: float) -> StreamPlan:
    return replace(plan, duration_s=plan.duration_s + idle_s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", default="7,8,9")
    ap.add_argument("--gestures", type=int, default=10)
    ap.add_argument("--idle-seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--scenario", choices=["", *SCENARIO_STREAMS], default="",
                    help="gestures: scenario gestures + idle; teleop: pick_and_place + two_people (no command)")
    ap.add_argument("--seeds", default="0-4", help="scenario seeds (with --scenario)")
    ap.add_argument("--model", default="")
    ap.add_argument("--threshold", type=float, default=None)
    ap.add_argument("--consecutive", type=int, default=None)
    ap.add_argument("--refractory", type=float, default=None)
    ap.add_argument("--settle-frames", type=int, default=None)
    ap.add_argument("--settle-motion", type=float, default=None)
    ap.add_argument("--json", default="", help="write the summary here")
    ap.add_argument("--grid", action="store_true",
                    help="also replay the recorded window scores with other threshold/consecutive/refractory")
    ap.add_argument("--drop", type=float, default=0.0,
                    help="with --scenario: lose each frame before the recognizer with this probability")
    ap.add_argument("--by-arrival", action="store_true",
                    help="with --scenario: give the recognizer no frame numbers (it counts arrivals, as before)")
    ap.add_argument("--plot", default="", help="write the first stream's timeline (PNG) here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = GestureConfig(model=args.model)
    over = {k: v for k, v in (("threshold", args.threshold), ("consecutive", args.consecutive),
                              ("refractory_s", args.refractory), ("settle_frames", args.settle_frames),
                              ("settle_motion", args.settle_motion)) if v is not None}
    cfg = replace(cfg, **over)
    step = cfg.frame_step
    rec = GestureRecognizer(gm.load(args.model), replace(cfg, frame_step=1))
    rec.trace = []
    traces = []  # per stream: (trace, segments, duration)
    window_s = cfg.window_frames * step / FPS
    tail = window_s + 0.5  # a gesture stays in the window this long after it ends
    total = None
    per = []
    frames = 0
    spent = 0.0
    if args.scenario:
        rec_s = GestureRecognizer(gm.load(args.model), cfg)  # every frame, the daemon's frame_step
        rec_s.trace = []
        lo, _, hi = args.seeds.partition("-")
        for seed in range(int(lo), int(hi or lo) + 1):
            rec_s.trace.clear()
            events, segs, dur, dt, n = run_scenario(rec_s, args.scenario, seed, args.idle_seconds,
                                                    print if args.verbose else None, args.drop, args.by_arrival)
            traces.append((list(rec_s.trace), segs, dur))
            frames += n // step
            spent += dt
            sc = score_stream(segs, [(lab, t) for lab, t, _ in events], dur, tail)
            total = sc if total is None else total + sc
            per.append({"seed": seed, "truth": [s.label for s in segs], "events": [e[0] for e in events],
                        "accuracy": sc.accuracy, "false": sc.false_triggers, "idle_s": sc.idle_s})
            print(f"seed {seed}: accuracy {_percent(sc)}  false {sc.false_triggers} in {sc.idle_s:.0f}s idle  "
                  f"truth {[s.label for s in segs]} events {[e[0] for e in events]}", flush=True)
    for sid in (int(s) for s in args.subjects.split(",") if s and not args.scenario):
        plan = with_idle_tail(plan_stream(args.seed, sid, args.gestures), args.idle_seconds)
        segs = [Segment(lab, s, e) for lab, s, e in plan.segments()]
        log = print if args.verbose else None
        if log:
            log(f"subject {sid}: " + ", ".join(f"{s.label}@{s.start_s:.1f}-{s.end_s:.1f}" for s in segs))
        rec.trace.clear()
        events, dt, n = run_stream(rec, plan, args.seed, step, log)
        traces.append((list(rec.trace), segs, plan.duration_s))
        frames += n
        spent += dt
        sc = score_stream(segs, [(lab, t) for lab, t, _ in events], plan.duration_s, tail)
        total = sc if total is None else total + sc
        per.append({"subject": sid, "truth": [s.label for s in segs], "events": [e[0] for e in events],
                    "accuracy": sc.accuracy, "false": sc.false_triggers, "idle_s": sc.idle_s})
        print(f"subject {sid}: accuracy {_percent(sc)}  false {sc.false_triggers} in {sc.idle_s:.0f}s idle  "
              f"truth {[s.label for s in segs]} events {[e[0] for e in events]}", flush=True)
    assert total is not None
    d = np.asarray(total.delays_s)
    summary = {
        "subjects": args.subjects, "gestures": total.true_gestures, "events": total.events,
        "levenshtein_accuracy": total.accuracy if total.true_gestures else None,  # undefined without gestures
        "edit_distance": total.edit_distance,
        "idle_min": total.idle_s / 60, "false_triggers": total.false_triggers,
        "false_per_idle_min": total.false_per_min,
        "delay_s_median": float(np.median(d)) if len(d) else None,
        "delay_s_mean": float(d.mean()) if len(d) else None, "delay_s_max": float(d.max()) if len(d) else None,
        "push_ms_per_used_frame": 1e3 * spent / max(frames, 1),
        "config": {"frame_step": step, "window_frames": cfg.window_frames, "stride_frames": cfg.stride_frames,
                   "threshold": cfg.threshold, "consecutive": cfg.consecutive, "refractory_s": cfg.refractory_s,
                   "settle_frames": cfg.settle_frames, "settle_motion": cfg.settle_motion},
        "per_subject": per, "command": " ".join(sys.argv),
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "per_subject"}, indent=1))
    if args.grid:
        summary["grid"] = grid(rec.model, cfg, traces, tail)
    if args.plot:
        plot_timeline(rec.model, cfg, *traces[0][:2], args.plot)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

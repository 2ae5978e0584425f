"""Online gesture recognition on continuous simulated streams: Levenshtein accuracy, idle triggers, delay.

    .venv/bin/python tools/eval_gesture_online.py --subjects 9,10,11 --gestures 10 --idle-seconds 30

Each subject performs `--gestures` random commands with 1.5–4 s idle gaps, then stands idle for
`--idle-seconds` (a fresh seed: none of these performances was trained on). Every frame goes through
the GestureRecognizer exactly as in the daemon (depth + skeleton + stamp).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from teleopd.config import GestureConfig
from teleopd.gesture import model as gm
from teleopd.gesture.recognizer import GestureRecognizer
from teleopd.gesture.scoring import Segment, StreamScore, score_stream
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


def with_idle_tail(plan: StreamPlan, idle_s: float) -> StreamPlan:
    return replace(plan, duration_s=plan.duration_s + idle_s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", default="9,10,11")
    ap.add_argument("--gestures", type=int, default=10)
    ap.add_argument("--idle-seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--model", default="")
    ap.add_argument("--threshold", type=float, default=None)
    ap.add_argument("--consecutive", type=int, default=None)
    ap.add_argument("--refractory", type=float, default=None)
    ap.add_argument("--json", default="", help="write the summary here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = GestureConfig(model=args.model)
    over = {k: v for k, v in (("threshold", args.threshold), ("consecutive", args.consecutive),
                              ("refractory_s", args.refractory)) if v is not None}
    cfg = replace(cfg, **over)
    step = cfg.frame_step
    rec = GestureRecognizer(gm.load(args.model), replace(cfg, frame_step=1))
    window_s = cfg.window_frames * step / FPS
    tail = window_s + 0.5  # a gesture stays in the window this long after it ends
    total = None
    per = []
    frames = 0
    spent = 0.0
    for sid in (int(s) for s in args.subjects.split(",")):
        plan = with_idle_tail(plan_stream(args.seed, sid, args.gestures), args.idle_seconds)
        segs = [Segment(lab, s, e) for lab, s, e in plan.segments()]
        log = print if args.verbose else None
        if log:
            log(f"subject {sid}: " + ", ".join(f"{s.label}@{s.start_s:.1f}-{s.end_s:.1f}" for s in segs))
        events, dt, n = run_stream(rec, plan, args.seed, step, log)
        frames += n
        spent += dt
        sc = score_stream(segs, [(lab, t) for lab, t, _ in events], plan.duration_s, tail)
        total = sc if total is None else total + sc
        per.append({"subject": sid, "truth": [s.label for s in segs], "events": [e[0] for e in events],
                    "accuracy": sc.accuracy, "false": sc.false_triggers, "idle_s": sc.idle_s})
        print(f"subject {sid}: accuracy {100 * sc.accuracy:.1f}%  false {sc.false_triggers} in {sc.idle_s:.0f}s idle  "
              f"truth {[s.label for s in segs]} events {[e[0] for e in events]}", flush=True)
    assert total is not None
    d = np.asarray(total.delays_s)
    summary = {
        "subjects": args.subjects, "gestures": total.true_gestures, "events": total.events,
        "levenshtein_accuracy": total.accuracy, "edit_distance": total.edit_distance,
        "idle_min": total.idle_s / 60, "false_triggers": total.false_triggers,
        "false_per_idle_min": total.false_per_min,
        "delay_s_median": float(np.median(d)) if len(d) else None,
        "delay_s_mean": float(d.mean()) if len(d) else None, "delay_s_max": float(d.max()) if len(d) else None,
        "push_ms_per_used_frame": 1e3 * spent / max(frames, 1),
        "config": {"frame_step": step, "window_frames": cfg.window_frames, "stride_frames": cfg.stride_frames,
                   "threshold": cfg.threshold, "consecutive": cfg.consecutive, "refractory_s": cfg.refractory_s},
        "per_subject": per, "command": " ".join(sys.argv),
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "per_subject"}, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

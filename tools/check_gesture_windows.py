"""Do training and the daemon see the same motion windows? The training path against the recognizer, same frames.

    .venv/bin/python tools/check_gesture_windows.py --subjects 400,440,441 --seed 4001

Training (tools/train_gesture.py render) pushes every rendered 15 Hz frame into a MotionImager; the
daemon's GestureRecognizer samples the 30 fps stream by the frames' stamps. Per fresh person this renders
one stream (6 gestures, 1.5–4 s gaps, 5 s idle tail) at 15 Hz, whole and only around the body, feeds
both paths, and prints the largest pixel difference of their windows and the recognizer's events.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import torch

from teleopd.gesture.motion import MotionImager, body_box
from teleopd.gesture.recognizer import GestureRecognizer
from teleopd.sim import Sensor
from teleopd.sim.streams import plan_stream, render_stream
from teleopd_train.gesture.scoring import Segment, score_stream


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", default="400,440,441")
    ap.add_argument("--seed", type=int, default=4001)
    args = ap.parse_args()
    torch.set_num_threads(1)
    sensor = Sensor()
    for sid in map(int, args.subjects.split(",")):
        plan = plan_stream(args.seed, sid, 6, idle_s=(1.5, 4.0))
        plan = replace(plan, duration_s=plan.duration_s + 5.0)
        segs = [Segment(*s) for s in plan.segments()]
        for box_of, name in ((body_box, "body window"), (None, "whole frame")):
            rec = GestureRecognizer()
            trained = MotionImager(45)  # the training cache's ring (memories up to 45 samples), read at t = 30
            worst, events = 0, []
            for f in render_stream(plan, args.seed, sensor, box_of=box_of, step=2):
                trained.push(f.depth, sensor.intrinsics, f.joints)
                if (r := rec.push(f.depth, sensor.intrinsics, f.joints, f.stamp_s)) is not None:
                    events.append((r.label, r.stamp_s))
                if rec.imager.filled >= rec.min_fill and trained.filled >= rec.cfg.window_frames:
                    diff = np.abs(rec.imager.image().astype(int) - trained.image(rec.cfg.window_frames).astype(int))
                    worst = max(worst, int(diff.max()))
            acc = score_stream(segs, events, plan.duration_s, 2.5).accuracy
            print(f"person {sid} ({name}): largest window difference {worst}/255, accuracy {100 * acc:.1f}%, "
                  f"truth {[s.label for s in segs]} events {[e[0] for e in events]}", flush=True)


if __name__ == "__main__":
    main()

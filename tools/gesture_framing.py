"""How the gesturing arm is framed in a set of simulated gesture streams, and how that goes with accuracy.

    .venv/bin/python tools/gesture_framing.py --seed 4001 --subjects 400-459 --gestures 6 \
        --accuracy docs/results/gesture_online_test_detail.json
    .venv/bin/python tools/gesture_framing.py --seed 20260613 --subjects 0-6,10-47 --gestures 20 --gaps 1.0-3.0

No rendering: each stream's plan (teleopd.sim.streams.plan_stream) is posed at the middle of every
gesture and the right hand, wrist and elbow are projected by the sensor's intrinsics. Per stream: the
share of its gestures with one of them above the image's top row, and the person's and camera's set-up.
With --accuracy (a `choose_gesture_rule.py --detail` JSON of the same streams, in order) the hard
streams (accuracy <= 50 %) are compared with the rest, and each figure's correlation with accuracy printed.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from eval_gesture_online import _ranges  # tools/ is on sys.path
from teleopd.sim.gestures import gesture_pose
from teleopd.sim.profiles import profile
from teleopd.sim.scene import Person
from teleopd.sim.streams import plan_stream

ARM = ("hand_right", "wrist_right", "elbow_right")


def framing(plan, sensor) -> dict:
    """One stream's set-up and the share of its gestures whose arm leaves the top of the image."""
    out_top = []
    for (_, spec), base in zip(plan.items, plan.bases, strict=True):
        pose, _ = gesture_pose(plan.subject, base, spec, 0.5 * spec.duration)
        joints = replace(plan.scene, people=[Person(plan.subject, pose)]).people_in_camera(solids=False)[0][0]
        out_top.append(min(sensor.fy * joints[j][1] / joints[j][2] + sensor.cy for j in ARM) < 0)
    return {"arm_out_top": float(np.mean(out_top)), "height_m": plan.subject.height,
            "distance_m": float(np.mean([b.z for b in plan.bases])), "camera_height_m": plan.scene.camera_height,
            "camera_pitch_rad": plan.scene.camera_pitch,
            "abs_yaw_rad": float(np.mean([abs(b.yaw) for b in plan.bases]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--subjects", required=True)
    ap.add_argument("--gestures", type=int, default=6)
    ap.add_argument("--gaps", default="1.5-4.0")
    ap.add_argument("--sensor-profile", default="kinect_v1")
    ap.add_argument("--accuracy", default="", help="choose_gesture_rule.py --detail JSON of these streams")
    args = ap.parse_args()
    gaps = tuple(float(v) for v in args.gaps.split("-"))
    sensor = profile(args.sensor_profile)
    rows = [framing(plan_stream(args.seed, s, args.gestures, idle_s=gaps), sensor) for s in _ranges(args.subjects)]
    keys = list(rows[0])
    table = {k: np.array([r[k] for r in rows]) for k in keys}
    print(f"{len(rows)} streams: gestures with the arm above the image {100 * table['arm_out_top'].mean():.1f} %, "
          f"streams with it in every gesture {100 * np.mean(table['arm_out_top'] == 1):.0f} %")
    if args.accuracy:
        acc = np.array(json.loads(open(args.accuracy).read())["per_stream_accuracy"][:len(rows)])
        hard = acc <= 0.5
        print(f"hard streams (accuracy <= 50 %): {int(hard.sum())}")
        for k in keys:
            v = table[k]
            print(f"  {k:17s} hard {v[hard].mean():.3f}  others {v[~hard].mean():.3f}  "
                  f"r with accuracy {np.corrcoef(v, acc)[0, 1]:+.2f}")


if __name__ == "__main__":
    main()

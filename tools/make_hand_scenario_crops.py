"""Hand crops from rendered scenarios (pick-and-place reaches), cut by the daemon's own crop, for training.

    .venv/bin/python tools/make_hand_scenario_crops.py --seeds 1000-1059 --out data/hand_pnp_train.npz

The crop dataset of tools/make_hand_dataset.py samples single poses; the pick-and-place task adds
what it lacks: an open hand seen from above with the fingers toward the sensor, a fist merged with
the carried box, the hand resting against the thigh. Seeds here must not overlap the evaluation
seeds of tools/eval_hand_filters.py (0-9, tuning 100-109): every seed is a new random subject.
Transition frames (truth kind "half") and frames without a crop are dropped.

Format: image_binarized, image_segmented, and the forearm-oriented image_binarized_forearm,
image_segmented_forearm (N, 50, 50) float16; label (N,) uint8 (0 open, 1 closed);
kind (N,) str; seq (N,) int32 = seed; scenario (N,) str; frame (N,) int32; one scalar per crop
setting (`teleopd.hand.crop.crop_settings`), checked by tools/train_hand.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from teleopd.config import HandConfig
from teleopd.hand.crop import ORIENTS, crop_hand, crop_settings


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1000-1059")
    ap.add_argument("--scenario", default="pick_and_place")
    ap.add_argument("--every", type=int, default=1, help="keep every n-th frame")
    ap.add_argument("--sensor-profile", default="kinect_v1", help="simulated camera (teleopd.sim.profiles)")
    ap.add_argument("--out", default="data/hand_pnp_train.npz")
    ap.add_argument("--occluder-margin-mm", type=float, default=HandConfig().occluder_margin_mm, help="0 = off")
    ap.add_argument("--surface-step-mm", type=float, default=HandConfig().surface_step_mm, help="0 = off")
    args = ap.parse_args(argv)
    from teleopd.sim.alloc import tune_allocator
    from teleopd.sim.profiles import profile
    from teleopd.sim.scenarios import play

    tune_allocator()
    a, b = (int(x) for x in args.seeds.split("-"))
    sensor = profile(args.sensor_profile)
    intr = sensor.intrinsics
    base = HandConfig(occluder_margin_mm=args.occluder_margin_mm, surface_step_mm=args.surface_step_mm)
    cfgs = {rep + ("" if orient == "none" else f"_{orient}"):
            dataclasses.replace(base, representation=rep, orient=orient)
            for rep in ("binarized", "segmented") for orient in ORIENTS}
    rows: dict[str, list] = {k: [] for k in [f"image_{key}" for key in cfgs] + ["label", "kind", "seq", "frame"]}
    for seed in tqdm(range(a, b + 1), desc=args.scenario, unit="seq"):
        for i, (frame, gt, _step) in enumerate(play(args.scenario, seed=seed, sensor=sensor)):
            if i % args.every or gt["transition"] or gt["hand"] not in ("open", "closed"):
                continue
            body = next((x for x in frame.bodies if x["body_id"] == gt["body_id"]), None)
            if body is None:
                continue
            joints = body["joints"]
            crops = {key: crop_hand(frame.depth, intr, joints["hand_right"], c, joints.get("elbow_right"))
                     for key, c in cfgs.items()}
            if not crops["binarized"].ok:
                continue
            for key, c in crops.items():
                rows[f"image_{key}"].append(c.image.astype(np.float16))
            rows["label"].append(int(gt["hand"] == "closed"))
            rows["kind"].append(gt["hand_pose"])
            rows["seq"].append(seed)
            rows["frame"].append(i)
    out = {k: np.array(v) for k, v in rows.items()}
    out["label"] = out["label"].astype(np.uint8)
    out["scenario"] = np.array(args.scenario)
    out.update(crop_settings(base))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **out)
    print(f"wrote {args.out}: {len(out['label'])} crops from seeds {a}-{b}, closed {out['label'].mean():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

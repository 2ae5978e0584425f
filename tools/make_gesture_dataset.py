"""Depth clips of the six command gestures (paper 2) from the synthetic Kinect, split by subject.

    .venv/bin/python tools/make_gesture_dataset.py --out data/gestures.npz      # 5 subjects × 6 gestures × 60
    .venv/bin/python tools/make_gesture_dataset.py --small --out /tmp/g.npz     # 2 × 6 × 3, for tests

Each clip: a user 1.8–3.5 m away (yaw ±30°, lateral offset, random camera height/pitch, wall,
sometimes clutter or a bystander) stands 0.1–0.4 s, performs one gesture (teleopd/sim/gestures.py
defines them) at speed 0.6–1.6× and amplitude 0.7–1.3×, and stands 0.1–0.4 s; 30 fps. Frames are
rendered at 320×240 (Sensor().scaled(0.5), f = 290 px: full noise model at that resolution) and the
skeleton comes from the tracker error model (jitter, hand-joint errors; no body loss here).

Stored per clip is a FIXED window around the body (the camera does not follow the user):
centre = hip_center + 0.35·torso·up, side = 3.6·torso (torso = |head − hip_center|, true joints of
the first frame) — a margin around teleopd.gesture.motion's 3-torso box — resized to S×S (S = --size,
120) by nearest neighbour. Because the window is a crop+scale of the image, it IS a depth image
with its own pinhole intrinsics (`intrinsics`), so the pipeline's body_box/body_crop/MotionImager
run on it unchanged: clip_motion_image(decode(frames of a clip, z_ref), intrinsics[c], skeletons).

Format (one compressed .npz; C clips, F frames in total):
  frames      (F, S, S) uint8    depth band around the body: 0 = no reading or > 1 m behind z_ref;
                                 v ≥ 1 means z = z_ref − 1.0 m + (v − 1)·(2.0 m / 254) (7.9 mm steps)
                                 (use decode(frames, z_ref_m) -> uint16 mm)
  clip_start  (C,) int64, clip_len (C,) int32   frames[clip_start[c] : clip_start[c] + clip_len[c]]
  label       (C,) uint8         index into gesture_names (circle, point_left, point_right, stop, turn_around, stand)
  subject     (C,) int16, split (C,) uint8 (0 train, 1 test = the last --test-subjects subjects)
  speed, amplitude (C,) float32; clockwise (C,) bool
  z_ref_m     (C,) float32       band centre: the body's (hip_center) true depth in the first frame
  intrinsics  (C, 4) float32     fx, fy, cx, cy of the stored S×S window
  origin      (C, 2) float32, side_px (C,) float32   the window in the 320×240 render (px)
  distance_m, yaw_deg (C,) float32
  skeleton    (F, 20, 3) float32 reported joints (optical frame, m; NaN when no body), joint_names order
  true_joints (F, 20, 3) float32 true joints
  phase       (F,) float32       gesture phase 0..1 (0 while standing before/after and for 'stand')
  attrs: size, fps, seed, gesture_names, joint_names, split_names, render_sensor (json)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from teleopd.sim import JOINT_NAMES, Background, Person, Pose, Scene, Sensor, SkeletonModel, SkeletonParams, Subject, render_frame  # noqa: E501
from teleopd.sim.alloc import tune_allocator
from teleopd.sim.gestures import GESTURES, GestureSpec, gesture_pose
from teleopd.sim.sampling import random_pose, random_yaw

FPS = 30.0
BAND_M = 1.0  # the stored band is z_ref ± BAND_M


def encode(mm: np.ndarray, z_ref_m: float) -> np.ndarray:
    """uint16 mm -> uint8 band code (see the module docstring)."""
    lo = z_ref_m * 1000.0 - BAND_M * 1000.0
    v = np.rint((mm.astype(np.float32) - lo) * (254.0 / (2000.0 * BAND_M))) + 1.0
    v = np.clip(v, 1, 255)
    return np.where((mm > 0) & (mm <= lo + 2000.0 * BAND_M), v, 0).astype(np.uint8)


def decode(frames: np.ndarray, z_ref_m: float) -> np.ndarray:
    """uint8 band code -> uint16 mm (0 stays 0)."""
    lo = z_ref_m * 1000.0 - BAND_M * 1000.0
    mm = lo + (frames.astype(np.float32) - 1.0) * (2000.0 * BAND_M / 254.0)
    return np.where(frames > 0, np.rint(mm), 0).astype(np.uint16)


def subject_of(seed: int, i: int) -> Subject:
    return Subject.sample(np.random.default_rng([seed, i, 0]), subject_id=i)


def gesture_clip(rng: np.random.Generator, subject: Subject, label: str, sensor: Sensor, size: int):
    """One clip: (frames (n, S, S) uint8, skeleton (n, 20, 3), true (n, 20, 3), phase (n,), meta)."""
    spec = GestureSpec.sample(rng, label)
    z = float(rng.uniform(1.8, 3.5))
    x = z * math.tan(rng.uniform(-0.2, 0.2))
    yaw = float(rng.uniform(-math.pi / 6, math.pi / 6))
    base = Pose(x=x, z=z, yaw=yaw, lean=float(rng.uniform(-0.03, 0.08)),
                knee_flex=tuple(rng.uniform(0.0, 0.1, 2)), stance=float(rng.uniform(0, 0.12)))
    scene = Scene(people=[Person(subject, base)], camera_height=float(rng.uniform(0.8, 1.2)),
                  camera_pitch=float(rng.uniform(0.0, 0.12)),
                  back_wall_z=(z + float(rng.uniform(0.5, 2.5))) if rng.random() < 0.85 else None)
    if rng.random() < 0.3:  # clutter away from the user
        hb = rng.uniform(0.1, 0.4, 3)
        scene.boxes.append((np.array([x + math.copysign(rng.uniform(0.9, 1.6), rng.normal()), -hb[1], z + rng.uniform(-0.5, 0.8)]),
                            random_yaw(rng), hb))
    static = scene.with_people([])
    bg = Background.of(static, sensor)
    if rng.random() < 0.1:  # a bystander standing aside (rendered on top, not tracked as the user)
        other = Subject.sample(rng, subject_id=-1)
        ox = x + math.copysign(float(rng.uniform(1.0, 1.8)), rng.normal())
        scene.people.append(Person(other, random_pose(rng, other, ox, float(np.clip(z + rng.uniform(-0.5, 1.0), 1.5, 4.2)),
                                                      float(rng.uniform(-1, 1)))))
    pre, post = float(rng.uniform(0.1, 0.4)), float(rng.uniform(0.1, 0.4))
    n = int(round((pre + spec.duration + post) * FPS))
    J0 = scene.people_in_camera(solids=False)[0][0]
    torso = float(np.linalg.norm(J0["head"] - J0["hip_center"]))
    up = (J0["head"] - J0["hip_center"]) / torso
    centre = J0["hip_center"] + 0.35 * torso * up
    cu, cv = sensor.project(centre)
    side_px = sensor.fx * 3.6 * torso / float(centre[2])
    u0, v0 = int(math.floor(cu - side_px / 2)), int(math.floor(cv - side_px / 2))
    sp = int(math.ceil(side_px))
    scale = size / sp
    intr = (sensor.fx * scale, sensor.fy * scale, (sensor.cx - u0 + 0.5) * scale - 0.5, (sensor.cy - v0 + 0.5) * scale - 0.5)
    z_ref = float(J0["hip_center"][2])
    skel = SkeletonModel(rng, SkeletonParams(loss_rate=0.0))
    frames = np.zeros((n, size, size), np.uint8)
    sk = np.full((n, 20, 3), np.nan, np.float32)
    tj = np.zeros((n, 20, 3), np.float32)
    phase = np.zeros(n, np.float32)
    for k in range(n):
        pose, ph = gesture_pose(subject, base, spec, k / FPS - pre)
        scene.people[0] = Person(subject, pose)
        f = render_frame(scene, sensor, rng, skel, roi=(u0, v0, u0 + sp, v0 + sp), background=bg)
        frames[k] = encode(cv2.resize(f.depth, (size, size), interpolation=cv2.INTER_NEAREST), z_ref)
        tj[k] = np.stack([f.joints[0][j] for j in JOINT_NAMES])
        mine = [b for b in f.bodies if b["body_id"] == skel.body_id(0)]
        if mine:
            sk[k] = np.array([mine[0]["joints"][j] for j in JOINT_NAMES], np.float32)
        phase[k] = ph
    meta = {"speed": spec.speed, "amplitude": spec.amplitude, "clockwise": spec.clockwise, "z_ref_m": z_ref,
            "intrinsics": intr, "origin": (u0, v0), "side_px": sp, "distance_m": z, "yaw_deg": math.degrees(yaw)}
    return frames, sk, tj, phase, meta


def generate(subjects: int, per_gesture: int, seed: int, size: int = 120, test_subjects: int | None = None,
             progress: bool = True) -> dict[str, np.ndarray]:
    sensor = Sensor().scaled(0.5)
    if test_subjects is None:
        test_subjects = max(1, round(0.2 * subjects)) if subjects > 1 else 0
    clips = []
    bar = tqdm(total=subjects * per_gesture * len(GESTURES), desc="gesture clips", unit="clip", disable=not progress)
    for i in range(subjects):
        subject = subject_of(seed, i)
        rng = np.random.default_rng([seed, i, 2])
        for k in range(per_gesture):
            for g, label in enumerate(GESTURES):
                c = gesture_clip(rng, subject, label, sensor, size)
                clips.append((g, i, int(i >= subjects - test_subjects), c))
                bar.update()
    bar.close()
    lens = np.array([len(c[3][0]) for c in clips], np.int32)
    out: dict[str, np.ndarray] = {
        "frames": np.concatenate([c[3][0] for c in clips]),
        "skeleton": np.concatenate([c[3][1] for c in clips]),
        "true_joints": np.concatenate([c[3][2] for c in clips]),
        "phase": np.concatenate([c[3][3] for c in clips]),
        "clip_len": lens,
        "clip_start": np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64),
        "label": np.array([c[0] for c in clips], np.uint8),
        "subject": np.array([c[1] for c in clips], np.int16),
        "split": np.array([c[2] for c in clips], np.uint8),
    }
    for key, t in (("speed", np.float32), ("amplitude", np.float32), ("clockwise", bool), ("z_ref_m", np.float32),
                   ("intrinsics", np.float32), ("origin", np.float32), ("side_px", np.float32),
                   ("distance_m", np.float32), ("yaw_deg", np.float32)):
        out[key] = np.array([c[3][4][key] for c in clips], dtype=t)
    out.update(size=np.int32(size), fps=np.float32(FPS), seed=np.int64(seed), gesture_names=np.array(GESTURES),
               joint_names=np.array(JOINT_NAMES), split_names=np.array(["train", "test"]),
               render_sensor=np.array(json.dumps(asdict(sensor))))
    return out


def contact_sheet(data: dict[str, np.ndarray], path: str | Path, per_row: int = 8) -> None:
    """PNG: per gesture, a row of clips: first frame, middle frame, and the clip's motion image (eq. 1)."""
    from teleopd.gesture.motion import clip_motion_image

    S = int(data["size"])
    rows = []
    for g, name in enumerate(GESTURES):
        tiles = []
        for c in np.flatnonzero(data["label"] == g)[:per_row]:
            s, n = int(data["clip_start"][c]), int(data["clip_len"][c])
            fr = data["frames"][s:s + n]
            mm = decode(fr, float(data["z_ref_m"][c]))
            intr = dict(zip(("fx", "fy", "cx", "cy"), map(float, data["intrinsics"][c])))
            sk = [None if np.isnan(j).any() else dict(zip(JOINT_NAMES, j.tolist())) for j in data["skeleton"][s:s + n]]
            mot = cv2.resize(clip_motion_image(list(mm), intr, sk), (S, S), interpolation=cv2.INTER_NEAREST)
            tiles.append(np.vstack([fr[n // 2], mot]))
        tiles += [np.zeros((2 * S, S), np.uint8)] * (per_row - len(tiles))
        row = cv2.cvtColor(np.hstack(tiles), cv2.COLOR_GRAY2BGR)
        cv2.putText(row, name, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 0), 1)
        rows.append(row)
    cv2.imwrite(str(path), np.vstack(rows))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--per-gesture", type=int, default=60, help="clips per gesture per subject")
    ap.add_argument("--test-subjects", type=int, default=None, help="held-out subjects (default: 20%%, at least 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=120)
    ap.add_argument("--small", action="store_true", help="2 subjects × 3 per gesture (tests)")
    ap.add_argument("--out", default="data/gestures.npz")
    ap.add_argument("--sheet", help="also write a contact-sheet PNG here")
    args = ap.parse_args(argv)
    if args.small:
        args.subjects, args.per_gesture = 2, 3
    tune_allocator()
    t0 = time.perf_counter()
    data = generate(args.subjects, args.per_gesture, args.seed, args.size, args.test_subjects)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".partial.npz")
    np.savez_compressed(tmp, **data)
    os.replace(tmp, out)  # atomic: a reader never sees a half-written file
    if args.sheet:
        contact_sheet(data, args.sheet)
    print(f"wrote {out}: {len(data['label'])} clips, {len(data['frames'])} frames, "
          f"{time.perf_counter() - t0:.1f} s, {out.stat().st_size / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

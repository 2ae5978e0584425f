"""Open/closed hand depth crops rendered by teleopd.sim, balanced per subject and split by subject.

Format (one compressed .npz; N samples; balanced open/closed within every subject):
  crops          (N, S, S) uint16  raw depth in mm (0 = no reading), S = --size (96): the full-res
                                   window [u0, u0+2h) × [v0, v0+2h) resized by nearest neighbour
  label          (N,) uint8        0 = open, 1 = closed (label_names)
  kind           (N,) uint8        hand pose, index into kind_names (open, fist, thumb_straight, half)
  curl           (N,) float32      mean finger curl 0..1 (half poses: 0.25–0.4 open, 0.6–0.8 closed)
  subject        (N,) int16        subject id (0..subjects-1)
  split          (N,) uint8        0 = train, 1 = test (split_names); test = the last --test-subjects subjects
  hand_uv        (N, 2) float32    projected SKELETON hand joint (u, v), full-frame px
  hand_depth_m   (N,) float32      skeleton hand joint z (m) = the d of L = K/d
  elbow_uv       (N, 2) float32    projected SKELETON elbow joint of the same arm (forearm direction)
  true_uv        (N, 2) float32    projected true hand centre; true_depth_m (N,) its z
  origin         (N, 2) int32      (u0, v0) of the window in the full frame (may be < 0: zero padding)
  half           (N,) int16        h = ceil(1.5 · fx · S / d) px, S = 62 / 580 m (window side 2h)
  scale          (N,) float32      S / (2h): crop px per full-frame px
  hand_error     (N,) bool         skeleton hand joint deliberately 3–8 cm off (tracker error)
  orientation    (N,) uint8        orientation_names: palm_to_sensor, sideways, fingers_to_sensor, palm_down, random
  fingers_view_deg, palm_view_deg (N,) float32  angle between the finger direction / palm normal and
                                   the direction to the sensor (0 = pointing at / facing the sensor)
  body_distance_m, yaw_deg (N,) float32  the user's floor distance and body yaw
  visible_px     (N,) int32        right-hand pixels visible in the full-res window (before noise)
  held           (N,) uint8        held_names: none, handle, box (in a closed hand), under_palm (--variety)
  near_body      (N,) bool         hand held close in front of the body (--variety)
  family         (N,) uint8        family_names: hand geometry family of the subject (--variety)
  attrs: K, size, seed, sensor (json), profile, renderer, variety, kind_names, label_names,
         split_names, orientation_names, held_names, family_names

To re-crop like the pipeline with L = K/d around the skeleton hand: in crop pixels the hand joint
sits at ((u - u0) · scale, (v - v0) · scale) and L_crop = fx · S / d · scale (= size / 3 when d is unchanged).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict

import cv2
import numpy as np
from tqdm import tqdm

from teleopd.sim import Sensor, SkeletonModel, Subject, render_frame
from teleopd.sim.raycast import RIGHT_HAND, person_label
from teleopd.sim.sampling import ORIENTATIONS, sample_hand_scene
from teleopd.sim.variety import FAMILIES, dress_scene, varied_subject

__all__ = ["HALF_M", "HELD", "K", "KINDS", "generate", "hand_sample", "subject_of"]

K = 62.0  # px·m at Kinect v1's 580 px
HALF_M = K / 580.0  # the crop's metric half-window; the stored window is 1.5× it
KINDS = ("open", "fist", "thumb_straight", "half")
HELD = ("", "handle", "box", "under_palm")
MAX_TRIES = 500  # hidden-hand draws in a row after which a subject is redrawn


def subject_of(seed: int, i: int, variety: bool = False, model: str = "capsule",
               redraw: int = 0) -> tuple[Subject, str]:
    """Subject i of a dataset seed (independent of how many samples are drawn) and its family;
    `redraw` > 0: the replacement drawn for a subject whose hand can never be seen."""
    rng = np.random.default_rng([seed, i, 0] + ([redraw] if redraw else []))
    if variety:
        return varied_subject(rng, i, model)
    return Subject.sample(rng, subject_id=i), "adult"


def hand_sample(rng: np.random.Generator, subject: Subject, closed: bool, sensor: Sensor, size: int,
                variety: bool = False):
    """One (crop, metadata) pair, or None when the hand is out of view or hidden."""
    if variety:
        scene, meta = sample_hand_scene(
            rng,
            subject,
            closed,
            near_body_p=0.15,
            depth_range=(max(0.85, sensor.min_range_m), min(3.9, sensor.max_range_m - 0.05)),
        )
        scene, dress = dress_scene(rng, scene, subject, closed)
        meta.update(dress)
    else:
        scene, meta = sample_hand_scene(rng, subject, closed)
        meta.update(held="", near_body=False)
    skel = SkeletonModel(rng)
    true_joints = scene.people_in_camera(solids=False)[0][0]
    reported, hand_error = skel.single(true_joints, scene.people[0].pose.yaw)
    p = np.array(reported["hand_right"])
    d = float(p[2])
    if not sensor.min_range_m <= d <= sensor.max_range_m:
        return None
    u, v = sensor.project(p)
    if not (0 <= u < sensor.width and 0 <= v < sensor.height):
        return None
    h = int(math.ceil(1.5 * sensor.fx * HALF_M / d))
    u0, v0 = int(round(u)) - h, int(round(v)) - h
    frame = render_frame(scene, sensor, rng, roi=(u0, v0, u0 + 2 * h, v0 + 2 * h))
    visible = int((frame.labels == person_label(0, RIGHT_HAND)).sum())
    # Expected hand area if seen flat: palm + fingers ≈ 0.75 · width · length.
    expect = 0.75 * subject.hand.palm_width * subject.hand.length * (sensor.fx / true_joints["hand_right"][2]) ** 2
    if visible < 0.12 * expect:
        return None  # hidden behind the body or clutter: the label would be meaningless
    crop = cv2.resize(frame.depth, (size, size), interpolation=cv2.INTER_NEAREST)
    shape = scene.people[0].pose.right.shape
    tu, tv = sensor.project(true_joints["hand_right"])
    e = reported["elbow_right"]
    eu, ev = sensor.project(np.array(e)) if e[2] > 1e-6 else (u, v)
    return crop, {
        "label": int(shape.label == "closed"), "kind": KINDS.index(shape.kind), "curl": float(np.mean(shape.curl)),
        "hand_uv": (u, v), "hand_depth_m": d,
        "elbow_uv": (eu, ev), "true_uv": (tu, tv), "true_depth_m": float(true_joints["hand_right"][2]),
        "origin": (u0, v0), "half": h, "scale": size / (2 * h), "hand_error": hand_error,
        "orientation": ORIENTATIONS.index(meta["orientation"]), "fingers_view_deg": meta["fingers_view_deg"],
        "palm_view_deg": meta["palm_view_deg"], "body_distance_m": meta["body_distance"],
        "yaw_deg": math.degrees(meta["yaw"]), "visible_px": visible,
        "held": HELD.index(meta["held"]), "near_body": bool(meta["near_body"]),
    }


def _subject_samples(seed: int, i: int, redraw: int, per_subject: int, sensor: Sensor, size: int, variety: bool,
                     renderer: str) -> tuple[str, list] | None:
    """Subject i's family and samples (balanced open/closed), or None if one sample finds the hand hidden
    MAX_TRIES times in a row. A subject that is never redrawn gets exactly the samples it always had."""
    subject, family = subject_of(seed, i, variety, renderer, redraw)
    rng = np.random.default_rng([seed, i, 1] + ([redraw] if redraw else []))
    samples = []
    for j in range(per_subject):
        closed = j % 2 == 1  # balanced within every subject
        for _ in range(MAX_TRIES):
            if (s := hand_sample(rng, subject, closed, sensor, size, variety)) is not None:
                samples.append(s)
                break
        else:
            return None
    return family, samples


def generate(subjects: int, per_subject: int, seed: int, size: int = 96, test_subjects: int | None = None,
             sensor: Sensor | None = None, progress: bool = True, variety: bool = False,
             renderer: str = "capsule") -> dict[str, np.ndarray]:
    """The dataset arrays (see the module docstring)."""
    sensor = sensor or Sensor()
    if renderer != "capsule" and not variety:
        raise ValueError("--renderer other than capsule needs --variety")
    if test_subjects is None:
        test_subjects = max(1, round(0.2 * subjects)) if subjects > 1 else 0
    n = subjects * per_subject
    crops = np.zeros((n, size, size), dtype=np.uint16)
    rows: list[dict] = []
    bar = tqdm(total=n, desc="hand crops", unit="img", disable=not progress, smoothing=0.05)
    families = []
    for i in range(subjects):
        redraw = 0
        while (got := _subject_samples(seed, i, redraw, per_subject, sensor, size, variety, renderer)) is None:
            redraw += 1  # e.g. a child's hand inside a wide sleeve: hidden in every pose
            print(f"seed {seed} subject {i}: hand hidden in {MAX_TRIES} draws in a row, subject redrawn ({redraw})",
                  file=sys.stderr)
        family, samples = got
        families.append(family)
        for crop, meta in samples:
            crops[len(rows)] = crop
            meta.update(subject=i, family=FAMILIES.index(family), split=int(i >= subjects - test_subjects))
            rows.append(meta)
            bar.update()
    bar.close()
    out: dict[str, np.ndarray] = {"crops": crops}
    types = {"label": np.uint8, "kind": np.uint8, "curl": np.float32, "subject": np.int16, "split": np.uint8,
             "hand_uv": np.float32, "hand_depth_m": np.float32,
             "elbow_uv": np.float32, "true_uv": np.float32, "true_depth_m": np.float32,
             "origin": np.int32, "half": np.int16, "scale": np.float32, "hand_error": bool,
             "orientation": np.uint8, "fingers_view_deg": np.float32, "palm_view_deg": np.float32,
             "body_distance_m": np.float32, "yaw_deg": np.float32, "visible_px": np.int32,
             "held": np.uint8, "near_body": bool, "family": np.uint8}
    for k, t in types.items():
        out[k] = np.array([r[k] for r in rows], dtype=t)
    out["K"] = np.float32(K)
    out["size"] = np.int32(size)
    out["seed"] = np.int64(seed)
    out["sensor"] = np.array(json.dumps(asdict(sensor)))
    out["kind_names"] = np.array(KINDS)
    out["label_names"] = np.array(["open", "closed"])
    out["split_names"] = np.array(["train", "test"])
    out["orientation_names"] = np.array(ORIENTATIONS)
    out["held_names"] = np.array(HELD)
    out["family_names"] = np.array(FAMILIES)
    out["profile"] = np.array(sensor.name)
    out["renderer"] = np.array(renderer)
    out["variety"] = np.array(bool(variety))
    return out

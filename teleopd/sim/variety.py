"""Variety for hand datasets: hand geometry families, clothing, gloves, held objects, sensor profiles.

    subject = varied_subject(rng, subject_id=3, model="ellipsoid")
    scene, meta = sample_hand_scene(rng, subject, closed=True)
    scene, extra = dress_scene(rng, scene, subject, closed=True)

Families (drawn per subject; sizes in metres of palm width across the knuckles):
  child        height 1.10–1.50, palm 0.050–0.068, slightly longer fingers for the palm
  adult        height 1.50–1.95, palm from height (as Subject.sample)
  large        height 1.75–2.00, palm 0.095–0.115, thick fingers
  slender      long thin fingers (finger_scale 0.75–0.9, palm_ratio 0.42–0.45)
  stocky       short thick fingers (finger_scale 1.1–1.3, palm_ratio 0.5–0.53)
Coverings: a glove (2–6 mm, dark in near infrared for time of flight) on 15 % of subjects, a loose
sleeve cuff on 35 %, a watch on 30 %. Per scene: a held object (handle or phone-sized box) in 40 %
of closed hands, a flat object under 10 % of open hands, and the hand brought close in front of the
body (done in `sample_hand_scene(near_body=...)`) or over a table (its clutter).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .body import Subject, body_to_ground
from .hand import HandDims
from .raycast import RIGHT_HAND, person_label
from .scene import Scene

__all__ = ["FAMILIES", "varied_subject", "dress_scene"]

FAMILIES = ("child", "adult", "large", "slender", "stocky")
_FAMILY_P = np.array([0.15, 0.35, 0.15, 0.175, 0.175])


def varied_subject(rng: np.random.Generator, subject_id: int, model: str = "capsule") -> tuple[Subject, str]:
    """A subject of a random geometry family with random coverings, and the family's name."""
    family = FAMILIES[int(rng.choice(len(FAMILIES), p=_FAMILY_P))]
    base = Subject.sample(rng, subject_id)
    ratio, scale, length = 0.47, 1.0, float(rng.uniform(2.05, 2.3))
    palm, height = base.hand.palm_width, base.height
    if family == "child":
        height = float(rng.uniform(1.10, 1.50))
        palm = float(rng.uniform(0.050, 0.068))
        length, ratio = float(rng.uniform(2.15, 2.4)), float(rng.uniform(0.44, 0.47))
    elif family == "large":
        height = float(rng.uniform(1.75, 2.00))
        palm, scale = float(rng.uniform(0.095, 0.115)), float(rng.uniform(1.05, 1.25))
    elif family == "slender":
        scale, ratio, length = float(rng.uniform(0.75, 0.9)), float(rng.uniform(0.42, 0.45)), float(rng.uniform(2.2, 2.45))
    elif family == "stocky":
        scale, ratio, length = float(rng.uniform(1.1, 1.3)), float(rng.uniform(0.5, 0.53)), float(rng.uniform(1.95, 2.15))
    glove = float(rng.uniform(0.002, 0.006)) if rng.random() < 0.15 else 0.0
    hand = HandDims(palm_width=palm, length=palm * length, palm_ratio=ratio, finger_scale=scale, glove_m=glove, model=model)
    subject = replace(base, height=height, hand=hand,
                      sleeve_m=float(rng.uniform(0.01, 0.04)) if rng.random() < 0.35 else 0.0,
                      watch=str(rng.choice(["left", "right"])) if rng.random() < 0.3 else "")
    return subject, family


def dress_scene(rng: np.random.Generator, scene: Scene, subject: Subject, closed: bool) -> tuple[Scene, dict]:
    """The scene with a held object or one under the hand, and glove albedo; what was added."""
    person = scene.people[0]
    arm = person.pose.right
    R, _ = body_to_ground(person.pose)
    # Hand frame in the floor frame (the joints are computed the same way in body.py).
    J = scene.with_people([person]).people_in_camera(solids=False)[0][0]
    cam_R, cam_t = scene.camera_from_floor()
    hand_f = cam_R.T @ (J["hand_right"] - cam_t)
    a = R @ (arm.fingers / np.linalg.norm(arm.fingers))
    n = R @ (arm.palm / np.linalg.norm(arm.palm))
    t = np.cross(a, n)
    boxes = list(scene.boxes)
    held = ""
    hd = subject.hand
    if closed and rng.random() < 0.4:
        if rng.random() < 0.6:  # a handle through the fist, across the palm
            half = np.array([rng.uniform(0.012, 0.02), rng.uniform(0.05, 0.1), rng.uniform(0.012, 0.02)])
            centre = hand_f + 0.3 * hd.palm_length * a + (0.6 * hd.thickness + half[0]) * n
            held = "handle"
        else:  # a phone-sized box in the grip
            half = np.array([rng.uniform(0.035, 0.05), rng.uniform(0.06, 0.08), rng.uniform(0.005, 0.01)])
            centre = hand_f + 0.4 * hd.palm_length * a + (0.5 * hd.thickness + half[2] + 0.01) * n
            held = "box"
        boxes.append((centre, np.stack([a, t, n], axis=1), half))
    elif not closed and rng.random() < 0.1 and (cam_R @ n) @ J["hand_right"] > 0.3 * np.linalg.norm(J["hand_right"]):
        # a flat object just under an open palm that faces away from the sensor
        half = np.array([rng.uniform(0.05, 0.1), rng.uniform(0.05, 0.1), rng.uniform(0.005, 0.02)])
        centre = hand_f + (0.5 * hd.thickness + half[2] + 0.01) * n
        boxes.append((centre, np.stack([a, t, n], axis=1), half))
        held = "under_palm"
    albedo = dict(scene.albedo)
    if hd.glove_m > 0:
        albedo[person_label(0, RIGHT_HAND)] = float(rng.uniform(0.08, 0.4))
    return replace(scene, boxes=boxes, albedo=albedo), {"held": held}

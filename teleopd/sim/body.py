"""Articulated human body from capsules and ellipsoids, driven by the 20 Kinect v1 joints.

Frames. The body frame B has axes (forward, left, up) of the person (right-handed, like ROS), its
origin on the floor below the pelvis. The ground frame G is level at the camera: x right, y down,
z forward (the optical frame before camera pitch). A user facing the camera (yaw 0) has forward =
-z_G and left = +x_G: their RIGHT hand is on the image's LEFT (smaller u, smaller x). Yaw is
positive when the user turns toward their own left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .hand import HandDims, HandPlacement, HandPose, hand_center, hand_primitives
from .raycast import BODY, LEFT_HAND, RIGHT_HAND, Primitives, person_label
from .vec import cross, norm, rot_about, unit


UP = np.array([0.0, 0.0, 1.0])
FORWARD = np.array([1.0, 0.0, 0.0])
LEFT = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Subject:
    """A seeded identity: body size, proportions, clothing bulk and hand size."""

    subject_id: int = 0
    height: float = 1.75  # metres, 1.50–1.95
    arm_scale: float = 1.0  # limb proportion factors
    leg_scale: float = 1.0
    shoulder_scale: float = 1.0
    girth: float = 1.0  # torso/limb thickness factor
    bulk: float = 0.01  # clothing thickness added to torso and limbs (m)
    hand: HandDims = field(default_factory=HandDims)
    sleeve_m: float = 0.0  # a loose sleeve cuff this much wider than the forearm, reaching over the wrist (0 = none)
    watch: str = ""  # wrist with a watch: "", "left" or "right"

    @staticmethod
    def sample(rng: np.random.Generator, subject_id: int = 0) -> "Subject":
        h = float(rng.uniform(1.50, 1.95))
        palm_w = float(np.clip(0.0486 * h + rng.normal(0, 0.005), 0.07, 0.10))
        return Subject(
            subject_id=subject_id, height=h,
            arm_scale=float(rng.uniform(0.94, 1.06)), leg_scale=float(rng.uniform(0.96, 1.04)),
            shoulder_scale=float(rng.uniform(0.9, 1.1)), girth=float(rng.uniform(0.85, 1.25)),
            bulk=float(rng.uniform(0.0, 0.035)),
            hand=HandDims(palm_width=palm_w, length=palm_w * float(rng.uniform(2.05, 2.3))),
        )

    @property
    def upper_arm(self) -> float:
        return 0.172 * self.height * self.arm_scale

    @property
    def forearm(self) -> float:
        return 0.157 * self.height * self.arm_scale

    @property
    def reach(self) -> float:
        """Shoulder-to-wrist length of the straight arm."""
        return self.upper_arm + self.forearm


@dataclass(frozen=True)
class ArmPose:
    """One arm: the hand ('hand' joint) relative to the shoulder and the hand's orientation, body frame."""

    hand_rel: np.ndarray  # hand joint minus shoulder joint (m), body frame
    fingers: np.ndarray  # unit finger direction, body frame
    palm: np.ndarray  # unit palm normal, body frame
    shape: HandPose = field(default_factory=HandPose)
    swivel: float = 0.35  # elbow rotation about the shoulder-wrist axis from straight down, outward (rad)


_RELAXED_SHAPE = HandPose("open", (0.25, 0.3, 0.3, 0.3), (0.1, 0.0, -0.05, -0.1), "open", 0.5)


def relaxed_arm(subject: Subject, side: str, shape: HandPose | None = None, swing: float = 0.0) -> ArmPose:
    """Arm hanging at the side (swing: forward angle in rad, for walking)."""
    s = -1.0 if side == "right" else 1.0
    down = np.array([math.sin(swing), 0.0, -math.cos(swing)])
    wrist_rel = 0.97 * subject.reach * down + np.array([0.0, 0.06 * s, 0.0])
    palm = np.array([0.0, -s, 0.0])  # palm faces the thigh
    hand = wrist_rel + 0.55 * subject.hand.palm_length * down
    return ArmPose(hand, down, palm, shape or _RELAXED_SHAPE, 0.2)


@dataclass(frozen=True)
class Pose:
    """Whole-body pose: floor position in G (x, z), yaw, torso lean, arms and legs."""

    x: float = 0.0
    z: float = 2.5
    yaw: float = 0.0  # rad, positive = turned toward the user's left
    lean: float = 0.0  # rad, torso pitched forward about the hips
    right: ArmPose | None = None  # None: relaxed
    left: ArmPose | None = None
    hip_flex: tuple[float, float] = (0.0, 0.0)  # (left, right) rad, thigh swung forward
    knee_flex: tuple[float, float] = (0.05, 0.05)  # (left, right) rad
    stance: float = 0.0  # extra half-distance between the feet (m)


def body_to_ground(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """R, o such that p_G = R p_B + o, with the floor at y_G = 0 (add the camera height after)."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    forward = np.array([s, 0.0, -c])
    left = np.array([c, 0.0, s])
    up = np.array([0.0, -1.0, 0.0])
    return np.stack([forward, left, up], axis=1), np.array([pose.x, 0.0, pose.z])


def two_link(shoulder, wrist, l1, l2, swivel, outward):
    """Elbow and (reach-clamped) wrist for a shoulder-wrist pair, the elbow swivelled outward from 'down'."""
    d = wrist - shoulder
    D = float(norm(d))
    D = min(max(D, abs(l1 - l2) + 1e-3), l1 + l2 - 1e-4)
    w = d / (norm(d) + 1e-12)
    wrist = shoulder + D * w
    x = (l1 * l1 - l2 * l2 + D * D) / (2 * D)
    rho = math.sqrt(max(l1 * l1 - x * x, 0.0))
    ref = -UP if abs(w @ UP) < 0.95 else FORWARD
    e1 = ref - (ref @ w) * w
    e1 /= norm(e1)
    e2 = cross(w, e1)
    if e2 @ outward < 0:
        e2 = -e2
    return shoulder + x * w + rho * (math.cos(swivel) * e1 + math.sin(swivel) * e2), wrist


def joints_and_prims(subject: Subject, pose: Pose, person: int = 0, solids: bool = True):
    """The 20 true joints (body frame B, dict name -> (3,)) and the body's solids (B frame; None
    when solids=False)."""
    H = subject.height
    sc = H / 1.75
    g, b = subject.girth, subject.bulk
    J: dict[str, np.ndarray] = {}
    hip_w = 0.048 * H
    # Legs first: the pelvis height follows the longer (straighter) leg.
    thigh, shank = 0.215 * H * subject.leg_scale, 0.24 * H * subject.leg_scale
    ankle_h = 0.045 * H
    legs = {}
    for i, side in enumerate(("left", "right")):
        phi, k = pose.hip_flex[i], pose.knee_flex[i]
        t_dir = np.array([math.sin(phi), 0.0, -math.cos(phi)])
        s_dir = np.array([math.sin(phi - k), 0.0, -math.cos(phi - k)])
        legs[side] = (t_dir, s_dir)
    drop = max(thigh * -t[2] + shank * -s[2] for t, s in legs.values())
    hip_h = drop + ankle_h
    hc = np.array([0.0, 0.0, hip_h + 0.02 * H])
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        t_dir, s_dir = legs[side]
        hip = np.array([0.0, sgn * (hip_w + pose.stance * 0.5), hip_h])
        knee = hip + thigh * t_dir
        ankle = knee + shank * s_dir
        foot = ankle + np.array([0.11 * sc, sgn * 0.01, -0.035 * sc])
        J[f"hip_{side}"], J[f"knee_{side}"], J[f"ankle_{side}"], J[f"foot_{side}"] = hip, knee, ankle, foot
    # Upper body, leaning about the hip centre.
    Rl = rot_about(LEFT, pose.lean)  # positive lean tips the torso forward

    def up_body(p):
        return hc + Rl @ p

    J["hip_center"] = hc
    J["spine"] = up_body(np.array([0.0, 0.0, 0.10 * H]))
    J["shoulder_center"] = up_body(np.array([0.0, 0.0, 0.295 * H]))
    J["head"] = up_body(np.array([0.01 * H, 0.0, 0.41 * H]))
    sw = 0.105 * H * subject.shoulder_scale
    hands = {}
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        sh = up_body(np.array([0.0, sgn * sw, 0.28 * H]))
        arm = getattr(pose, side) or relaxed_arm(subject, side)
        hand_pos = sh + arm.hand_rel
        place = HandPlacement(np.zeros(3), arm.fingers / norm(arm.fingers),
                              arm.palm / norm(arm.palm), side)
        wrist_target = hand_pos - (hand_center(subject.hand, place) - place.wrist)
        elbow, wrist = two_link(sh, wrist_target, subject.upper_arm, subject.forearm, arm.swivel,
                                 sgn * LEFT)
        place = replace(place, wrist=wrist)
        J[f"shoulder_{side}"], J[f"elbow_{side}"], J[f"wrist_{side}"] = sh, elbow, wrist
        J[f"hand_{side}"] = hand_center(subject.hand, place)
        hands[side] = (arm.shape, place)

    if not solids:
        return J, None
    body = person_label(person, BODY)
    prims = Primitives()
    axes = Rl  # torso axes (columns: forward, left, up) after lean
    prims.ellipsoids += [
        (J["head"], axes, np.array([0.10, 0.078, 0.115]) * sc, body),
        (up_body(np.array([0.0, 0.0, 0.215 * H])), axes,
         np.array([0.105 * g * sc + b, 0.165 * g * sc + b, 0.125 * H]), body),
        (up_body(np.array([0.0, 0.0, 0.04 * H])), axes,
         np.array([0.11 * g * sc + b, 0.155 * g * sc + b, 0.1 * H]), body),
    ]
    r_arm = 0.047 * sc * math.sqrt(g) + b
    r_fore = 0.034 * sc * math.sqrt(g) + 0.6 * b
    r_thigh = 0.075 * sc * g + b
    r_shank = 0.05 * sc * math.sqrt(g) + 0.6 * b
    neck_top = up_body(np.array([0.0, 0.0, 0.36 * H]))
    prims.capsules += [
        (J["shoulder_center"], neck_top, 0.055 * sc, body),
        (J["shoulder_left"], J["shoulder_right"], 0.055 * sc + b, body),
    ]
    for side in ("left", "right"):
        prims.capsules += [
            (J[f"shoulder_{side}"], J[f"elbow_{side}"], r_arm, body),
            (J[f"elbow_{side}"], J[f"wrist_{side}"], r_fore, body),
            (J[f"hip_{side}"], J[f"knee_{side}"], r_thigh, body),
            (J[f"knee_{side}"], J[f"ankle_{side}"], r_shank, body),
            (J[f"ankle_{side}"], J[f"foot_{side}"], 0.042 * sc, body),
        ]
        fore = unit(J[f"wrist_{side}"] - J[f"elbow_{side}"])
        if subject.sleeve_m > 0:  # the cuff ends just past the wrist crease
            prims.capsules.append((J[f"elbow_{side}"], J[f"wrist_{side}"] + 0.02 * fore, r_fore + subject.sleeve_m, body))
        if subject.watch == side:
            prims.capsules.append((J[f"wrist_{side}"] - 0.045 * fore, J[f"wrist_{side}"] - 0.02 * fore, r_fore + 0.009, body))
        shape, place = hands[side]
        part = RIGHT_HAND if side == "right" else LEFT_HAND
        prims.extend(hand_primitives(subject.hand, shape, place, person_label(person, part)))
    return J, prims


def person_in_ground(subject: Subject, pose: Pose, person: int = 0, solids: bool = True):
    """Joints (name -> (3,)) and solids (None when solids=False) in the floor frame (floor at y = 0)."""
    J, prims = joints_and_prims(subject, pose, person, solids)
    R, o = body_to_ground(pose)
    return {k: R @ v + o for k, v in J.items()}, (prims.transformed(R, o) if solids else None)

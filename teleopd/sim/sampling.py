"""Random people, reaches, hand orientations and scenes for datasets (each call independent)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .body import FORWARD, LEFT, UP, ArmPose, Pose, Subject, body_to_ground, joints_and_prims, two_link
from .hand import HandPose
from .scene import Person, Scene
from .vec import cross, rot_about, unit

ORIENTATIONS = ("palm_to_sensor", "sideways", "fingers_to_sensor", "palm_down", "random")
_ORIENT_P = np.array([0.3, 0.25, 0.2, 0.1, 0.15])


def random_rotation(rng: np.random.Generator, sigma: float) -> np.ndarray:
    """Rotation about a random axis by an angle ~ N(0, sigma) rad."""
    return rot_about(unit(rng.normal(0, 1, 3)), float(rng.normal(0, sigma)))


def hand_orientation(rng: np.random.Generator, mode: str, view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finger direction a and palm normal n (body frame) for an orientation mode; view = unit ray camera→hand."""
    if mode == "palm_to_sensor":
        n = -view
        a = unit(UP - (UP @ n) * n)
        a = rot_about(n, rng.uniform(-1.2, 1.2)) @ a
    elif mode == "sideways":
        n = unit(cross(view, UP)) * (1 if rng.random() < 0.5 else -1)
        a = unit(UP - (UP @ n) * n)
        a = rot_about(n, rng.uniform(-1.6, 1.6)) @ a
    elif mode == "fingers_to_sensor":
        a = -view
        ref = unit(cross(a, UP))
        n = rot_about(a, rng.uniform(-math.pi, math.pi)) @ ref
    elif mode == "palm_down":
        n = -UP
        a = rot_about(UP, rng.uniform(-1.0, 1.0)) @ FORWARD
    else:
        R = random_rotation(rng, 3.0)
        a, n = R[:, 0], R[:, 2]
    R = random_rotation(rng, 0.2)
    a, n = R @ a, R @ n
    n = unit(n - (n @ a) * a)
    return unit(a), n


def shoulder_positions(subject: Subject, pose: Pose) -> dict[str, np.ndarray]:
    """Shoulder joints (body frame) of a pose; they do not depend on the arms."""
    J, _ = joints_and_prims(subject, replace(pose, right=None, left=None), solids=False)
    return {s: J[f"shoulder_{s}"] for s in ("left", "right")}


def reach_target(rng: np.random.Generator, subject: Subject, side: str = "right") -> np.ndarray:
    """Hand joint relative to the shoulder across the reachable space in front of and beside the body."""
    s = -1.0 if side == "right" else 1.0
    while True:
        az = rng.uniform(math.radians(-35), math.radians(100))  # from forward toward the outside
        el = rng.uniform(math.radians(-60), math.radians(75))
        r = subject.reach * rng.uniform(0.35, 0.97)
        d = math.cos(el) * math.cos(az) * FORWARD + math.cos(el) * math.sin(az) * s * LEFT + math.sin(el) * UP
        rel = r * d
        # Reject hands inside the torso (close to the body's front, within its width).
        if rel @ FORWARD < 0.2 and abs(s * 0.105 * subject.height + rel @ LEFT) < 0.22 and rel @ UP < 0.1:
            continue
        return rel


def fit_arm(rng: np.random.Generator, subject: Subject, shoulder: np.ndarray, rel: np.ndarray,
            a: np.ndarray, n: np.ndarray, shape: HandPose, side: str = "right") -> ArmPose | None:
    """An ArmPose reaching rel with hand axes (a, n), elbow swivel chosen for the least wrist bend;
    None when no swivel keeps the wrist within 80° of the forearm."""
    s = -1.0 if side == "right" else 1.0
    wrist = shoulder + rel - 0.55 * subject.hand.palm_length * a
    best, best_sw = None, 0.0
    for sw in (-0.3, 0.0, 0.3, 0.6, 0.9, 1.2, 1.5):
        elbow, w = two_link(shoulder, wrist, subject.upper_arm, subject.forearm, sw, s * LEFT)
        ang = math.degrees(math.acos(np.clip(unit(w - elbow) @ a, -1, 1)))
        if best is None or ang < best:
            best, best_sw = ang, sw
    if best > 80.0:
        return None
    return ArmPose(rel, a, n, shape, best_sw + float(rng.uniform(-0.1, 0.1)))


def hand_shape(rng: np.random.Generator, closed: bool) -> HandPose:
    """Balanced shapes: open = open (85%) or half-open; closed = fist (55%), thumb_straight (30%), half-closed."""
    u = rng.random()
    if closed:
        kind = "fist" if u < 0.55 else "thumb_straight" if u < 0.85 else "half"
    else:
        kind = "open" if u < 0.85 else "half"
    return HandPose.sample(rng, kind, closed)


def random_clutter(rng: np.random.Generator, hand_f: np.ndarray, body_f: np.ndarray) -> list:
    """A table below the hand with boxes on it and/or loose boxes near it (floor frame F)."""
    boxes = []
    hand_h = -hand_f[1]
    if rng.random() < 0.35 and hand_h > 0.75:
        top = float(np.clip(hand_h - rng.uniform(0.08, 0.4), 0.6, 1.1))
        cx = hand_f[0] + rng.uniform(-0.25, 0.25)
        cz = min(hand_f[2] + rng.uniform(-0.15, 0.1), body_f[2] - 0.25)
        half = np.array([rng.uniform(0.3, 0.6), top / 2, rng.uniform(0.2, 0.35)])
        boxes.append((np.array([cx, -top / 2, cz]), np.eye(3), half))
        for _ in range(int(rng.integers(0, 3))):
            hb = rng.uniform(0.03, 0.12, 3)
            c = np.array([cx + rng.uniform(-0.3, 0.3), -top - hb[1], cz + rng.uniform(-0.15, 0.15)])
            boxes.append((c, random_yaw(rng), hb))
    if rng.random() < 0.2:
        hb = rng.uniform(0.05, 0.25, 3)
        c = hand_f + rng.normal(0, 0.3, 3) + np.array([0, 0, rng.uniform(0.1, 0.8)])
        boxes.append((c, random_yaw(rng), hb))
    return boxes


def random_yaw(rng: np.random.Generator) -> np.ndarray:
    t = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def random_pose(rng: np.random.Generator, subject: Subject, x: float, z: float, yaw: float) -> Pose:
    """A standing pose with random reaching arms (for bystanders and the free arm)."""
    pose = Pose(x=x, z=z, yaw=yaw, lean=float(rng.uniform(-0.05, 0.15)),
                knee_flex=tuple(rng.uniform(0.0, 0.15, 2)), stance=float(rng.uniform(0, 0.15)))
    sh = shoulder_positions(subject, pose)
    arms = {}
    for side in ("left", "right"):
        if rng.random() < 0.5:
            continue
        rel = reach_target(rng, subject, side)
        for _ in range(5):
            a, n = hand_orientation(rng, ORIENTATIONS[-1], FORWARD)
            arm = fit_arm(rng, subject, sh[side], rel, a, n, HandPose.sample(rng, "open" if rng.random() < .5 else "fist"), side)
            if arm is not None:
                arms[side] = arm
                break
    return replace(pose, **arms)


def near_body_target(rng: np.random.Generator) -> np.ndarray:
    """Right hand joint relative to the right shoulder, close in front of the chest or belly."""
    return (rng.uniform(0.17, 0.3) * FORWARD + rng.uniform(0.0, 0.25) * LEFT + rng.uniform(-0.5, -0.05) * UP)


def sample_hand_scene(rng: np.random.Generator, subject: Subject, closed: bool,
                      max_tries: int = 200, near_body_p: float = 0.0,
                      depth_range: tuple[float, float] = (0.85, 3.9)) -> tuple[Scene, dict]:
    """A scene with `subject` reaching with the right hand, hand shape of the given class, and
    metadata (orientation mode and angles, body distance, yaw). Hand depth within depth_range;
    with probability near_body_p the hand is held close in front of the body."""
    for _ in range(max_tries):
        z = float(rng.uniform(1.0, 4.3))
        x = z * math.tan(rng.uniform(-0.38, 0.38))
        yaw = float(rng.uniform(-math.pi / 3, math.pi / 3))
        cam_h = float(rng.uniform(0.7, 1.3))
        pitch = float(rng.uniform(-0.05, 0.2))
        pose = Pose(x=x, z=z, yaw=yaw, lean=float(rng.uniform(-0.05, 0.25)),
                    knee_flex=tuple(rng.uniform(0.0, 0.15, 2)), stance=float(rng.uniform(0, 0.15)))
        sh = shoulder_positions(subject, pose)
        near = near_body_p > 0 and rng.random() < near_body_p
        rel = near_body_target(rng) if near else reach_target(rng, subject, "right")
        R, o = body_to_ground(pose)
        hand_f = R @ (sh["right"] + rel) + o
        cam_f = np.array([0.0, -cam_h, 0.0])
        view = unit(R.T @ (hand_f - cam_f))  # camera->hand ray, body frame
        mode = ORIENTATIONS[int(rng.choice(len(ORIENTATIONS), p=_ORIENT_P))]
        shape = hand_shape(rng, closed)
        arm = None
        for _ in range(6):
            a, n = hand_orientation(rng, mode, view)
            arm = fit_arm(rng, subject, sh["right"], rel, a, n, shape, "right")
            if arm is not None:
                break
        if arm is None:
            continue
        left = None
        if rng.random() < 0.4:
            lrel = reach_target(rng, subject, "left")
            la, ln = hand_orientation(rng, "random", view)
            left = fit_arm(rng, subject, sh["left"], lrel, la, ln,
                           HandPose.sample(rng, "open" if rng.random() < 0.5 else "fist"), "left")
        pose = replace(pose, right=arm, left=left)
        scene = Scene(people=[Person(subject, pose)], camera_height=cam_h, camera_pitch=pitch,
                      back_wall_z=(z + float(rng.uniform(0.3, 3.0))) if rng.random() < 0.85 else None,
                      side_wall_x=(x + math.copysign(float(rng.uniform(1.0, 2.5)), x)
                                   if rng.random() < 0.2 else None),
                      boxes=random_clutter(rng, hand_f, o))
        if rng.random() < 0.15:
            other = Subject.sample(rng, subject_id=-1)
            ox = x + math.copysign(float(rng.uniform(0.7, 1.5)), rng.normal())
            oz = float(np.clip(z + rng.uniform(-1.0, 1.0), 1.0, 4.5))
            scene.people.append(Person(other, random_pose(rng, other, ox, oz, float(rng.uniform(-1, 1)))))
        cam_R, cam_t = scene.camera_from_floor()
        hand_c = cam_R @ hand_f + cam_t
        if not depth_range[0] <= hand_c[2] <= depth_range[1]:
            continue
        view_c = unit(hand_c)
        a_c, n_c = cam_R @ (R @ arm.fingers), cam_R @ (R @ arm.palm)
        meta = {
            "orientation": mode,
            "fingers_view_deg": math.degrees(math.acos(np.clip(-a_c @ view_c, -1, 1))),
            "palm_view_deg": math.degrees(math.acos(np.clip(-n_c @ view_c, -1, 1))),
            "body_distance": z, "yaw": yaw, "near_body": near,
        }
        return scene, meta
    raise RuntimeError("could not sample a hand scene")

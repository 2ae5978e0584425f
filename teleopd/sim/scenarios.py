"""Scripted, seeded scenarios with per-frame ground truth, and a player that renders them.

    for frame, truth in play("pick_and_place", seed=0):   # Frame (depth, bodies, ...), GroundTruth fields
        ...

Scenarios (30 fps; all deterministic by seed; the controlling user's RIGHT hand is the one judged):
  pick_and_place  paper 1 §4.3: open hand over the object on a table, close (transition marked),
                  carry the object to another spot, open, withdraw: ~200 frames. Fingers point
                  toward the sensor (the hard case of §4.3); some runs close with the thumb straight.
  gestures        the six gestures of paper 2 in random order, each at 0.6–1.6× speed and varied
                  amplitude, with 0.5–1.0 s of standing between them and 1 s after the last: ~21 s.
  idle            standing still with postural sway, arms relaxed: 10 s.
  walk_turn       walking sideways across the view and back while turning (yaw ±60°), the right
                  hand held still relative to the body (open, then closed): 12 s. The body-invariant
                  mapping should see a constant hand.
  two_people      the user opens/closes the hand in reaches while a second person walks behind
                  and beside them: 10 s (users = 2, truth body_id = the user's).
  dropouts        reaches with open/close while the sensor misbehaves: depth frames of zeros,
                  skeleton losses (then usually a new body id), and frames never published: 10 s.
  mix             all of the above in turn, forever (seed, seed+1, ...).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from .body import FORWARD, LEFT, UP, ArmPose, Pose, Subject, relaxed_arm
from .gestures import GESTURES, GestureSpec, gesture_pose
from .hand import HandPose
from .sampling import shoulder_positions
from .scene import Background, Frame, Person, Scene, render_frame
from .sensor import Sensor
from .skeleton import SkeletonModel
from .vec import rot_about, unit

SCENARIOS = ("pick_and_place", "gestures", "idle", "walk_turn", "two_people", "dropouts", "mix")


@dataclass
class Step:
    """One frame of a scenario: who is where, and the truth that is not derived from rendering."""

    stage: Scene  # static part (no people); the same object across frames while the stage is unchanged
    people: list[Person]
    scenario: str
    gesture: str = "stand"
    gesture_phase: float = 0.0
    controller: int = 0  # index of the controlling user in people (-1: none)
    depth_dropout: bool = False  # the depth frame reads all zeros
    skeleton_dropout: bool = False  # no bodies reported
    skip: bool = False  # nothing is published for this frame (the truth still is)
    extra_boxes: list = field(default_factory=list)  # moving clutter (a carried object), floor frame


def _smooth(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (10 + x * (-15 + 6 * x))  # minimum jerk


@dataclass(frozen=True)
class Key:
    """Right-arm keyframe: time (s), hand rel. shoulder (body frame), finger dir, palm normal, shape."""

    t: float
    hand: np.ndarray
    fingers: np.ndarray
    palm: np.ndarray
    shape: HandPose
    swivel: float = 0.4


def arm_at(keys: list[Key], t: float, shape_time: float = 0.33) -> ArmPose:
    """Interpolated arm; the hand shape changes during the last `shape_time` s before a key whose
    shape differs, so transitions are short and explicit."""
    if t <= keys[0].t:
        k = keys[0]
        return ArmPose(k.hand, k.fingers, k.palm, k.shape, k.swivel)
    for a, b in zip(keys, keys[1:]):
        if t <= b.t:
            w = _smooth((t - a.t) / max(b.t - a.t, 1e-6))
            hand = (1 - w) * a.hand + w * b.hand
            fingers = unit((1 - w) * a.fingers + w * b.fingers)
            palm = (1 - w) * a.palm + w * b.palm
            palm = unit(palm - (palm @ fingers) * fingers)
            if a.shape is b.shape:
                shape = a.shape
            else:
                ws = min(max((t - (b.t - shape_time)) / shape_time, 0.0), 1.0)
                shape = HandPose.blend(a.shape, b.shape, ws)
            return ArmPose(hand, fingers, palm, shape, (1 - w) * a.swivel + w * b.swivel)
    k = keys[-1]
    return ArmPose(k.hand, k.fingers, k.palm, k.shape, k.swivel)


def _stage(rng: np.random.Generator, z: float, boxes=None) -> Scene:
    return Scene(camera_height=float(rng.uniform(0.85, 1.15)), camera_pitch=float(rng.uniform(0.0, 0.1)),
                 back_wall_z=z + float(rng.uniform(0.8, 2.0)), boxes=boxes or [])


def _body_pose(rng: np.random.Generator, z: float, yaw_deg: float = 25.0, x: float | None = None) -> Pose:
    return Pose(x=float(rng.uniform(-0.3, 0.3)) if x is None else x, z=z,
                yaw=math.radians(float(rng.uniform(-yaw_deg, yaw_deg))), lean=float(rng.uniform(0.0, 0.1)),
                knee_flex=tuple(rng.uniform(0.02, 0.1, 2)), stance=float(rng.uniform(0.0, 0.1)))


def _to_floor(pose: Pose, p_body: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    R = np.stack([np.array([s, 0.0, -c]), np.array([c, 0.0, s]), np.array([0.0, -1.0, 0.0])], axis=1)
    return R @ p_body + np.array([pose.x, 0.0, pose.z])


def pick_and_place(rng: np.random.Generator, fps: float = 30.0) -> Iterator[Step]:
    subject = Subject.sample(rng)
    z = float(rng.uniform(2.0, 2.8))
    pose = _body_pose(rng, z)
    sh = shoulder_positions(subject, pose)["right"]
    reach = subject.reach
    # Object spots relative to the right shoulder (body frame), below shoulder height.
    A = np.array([0.62 * reach, float(rng.uniform(-0.3, 0.0)), -0.42])
    B = np.array([0.58 * reach, float(rng.uniform(0.05, 0.3)), -0.40])
    obj_half = rng.uniform(0.03, 0.05, 3)
    lift = 0.05 + obj_half[1]  # hand joint above the object's centre
    tilt = math.radians(float(rng.uniform(15, 40)))
    turn = math.radians(float(rng.uniform(-30, 30)))
    fingers = unit(rot_about(UP, turn) @ (math.cos(tilt) * FORWARD - math.sin(tilt) * UP))
    palm = unit(-UP - (-UP @ fingers) * fingers)
    open_ = HandPose.sample(rng, "open")
    closed = HandPose.sample(rng, "thumb_straight" if rng.random() < 0.3 else "fist")
    rest = relaxed_arm(subject, "right")
    # Table under the spots: top just below the object bottoms, in the floor frame.
    top_h = -(_to_floor(pose, sh + A)[1]) - obj_half[1]
    centre_b = (sh + (A + B) / 2) * np.array([1, 1, 0])
    c_f = _to_floor(pose, centre_b + np.array([0.05, 0.0, 0.0]))
    table = (np.array([c_f[0], -top_h / 2, c_f[2]]), _yaw_matrix(pose.yaw), np.array([0.45, top_h / 2, 0.3]))
    stage = _stage(rng, z, [table])
    hover = np.array([0.0, 0.0, 0.12])
    T = [0.0, 0.4, 1.6, 2.1, 2.6, 3.0, 4.4, 4.9, 5.4, 5.8, 6.7]
    keys = [
        Key(T[0], rest.hand_rel, rest.fingers, rest.palm, open_, 0.2),
        Key(T[1], rest.hand_rel, rest.fingers, rest.palm, open_, 0.2),
        Key(T[2], A + np.array([0, 0, lift]) + hover, fingers, palm, open_),  # over the object
        Key(T[3], A + np.array([0, 0, lift]), fingers, palm, open_),  # down to it
        Key(T[4], A + np.array([0, 0, lift]), fingers, palm, closed),  # grasp (transition just before)
        Key(T[5], A + np.array([0, 0, lift]) + hover, fingers, palm, closed),  # lift
        Key(T[6], B + np.array([0, 0, lift]) + hover, fingers, palm, closed),  # carry
        Key(T[7], B + np.array([0, 0, lift]), fingers, palm, closed),  # put down
        Key(T[8], B + np.array([0, 0, lift]), fingers, palm, open_),  # release
        Key(T[9], B + np.array([0, 0, lift]) + hover, fingers, palm, open_),
        Key(T[10], rest.hand_rel, rest.fingers, rest.palm, open_, 0.2),
    ]
    n = int(round(T[-1] * fps))
    for k in range(n):
        t = k / fps
        arm = arm_at(keys, t)
        p = replace(pose, right=arm)
        # The object sits on the table until grasped, travels under the hand, stays at B after release.
        if t < T[4]:
            obj_b = sh + A
        elif t < T[8]:
            obj_b = sh + arm.hand_rel - np.array([0, 0, lift])
        else:
            obj_b = sh + B
        obj = (_to_floor(pose, obj_b), _yaw_matrix(pose.yaw), obj_half)
        yield Step(stage, [Person(subject, p)], "pick_and_place", extra_boxes=[obj])


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


TAIL_STAND_S = 1.0  # standing after the last gesture of `gestures`


def gestures(rng: np.random.Generator, fps: float = 30.0) -> Iterator[Step]:
    subject = Subject.sample(rng)
    z = float(rng.uniform(2.0, 3.2))
    base = _body_pose(rng, z, yaw_deg=20)
    stage = _stage(rng, z)
    order = list(rng.permutation(GESTURES))
    t_total = 0.0
    for label in order:
        gap = float(rng.uniform(0.5, 1.0))
        for k in range(int(round(gap * fps))):
            pose, _ = gesture_pose(subject, base, GestureSpec("stand", jitter=(0.1, 0, 0)), t_total + k / fps)
            yield Step(stage, [Person(subject, pose)], "gestures")
        t_total += gap
        spec = GestureSpec.sample(rng, label)
        for k in range(int(round(spec.duration * fps))):
            pose, ph = gesture_pose(subject, base, spec, k / fps)
            yield Step(stage, [Person(subject, pose)], "gestures", gesture=label, gesture_phase=ph)
        t_total += spec.duration
    # The user rests after the last gesture too: a recognizer sees every gesture end, as it would live.
    for k in range(int(round(TAIL_STAND_S * fps))):
        pose, _ = gesture_pose(subject, base, GestureSpec("stand", jitter=(0.1, 0, 0)), t_total + k / fps)
        yield Step(stage, [Person(subject, pose)], "gestures")


def idle(rng: np.random.Generator, fps: float = 30.0, seconds: float = 10.0) -> Iterator[Step]:
    subject = Subject.sample(rng)
    z = float(rng.uniform(1.8, 3.5))
    base = _body_pose(rng, z, yaw_deg=30)
    stage = _stage(rng, z)
    spec = GestureSpec("stand", jitter=(float(rng.uniform(-1, 1)), 0, 0))
    for k in range(int(round(seconds * fps))):
        pose, _ = gesture_pose(subject, base, spec, k / fps)
        yield Step(stage, [Person(subject, pose)], "idle")


def _walk(pose: Pose, phase: float, amp: float = 0.35) -> Pose:
    """Leg swing of walking at gait phase `phase` (rad)."""
    s = math.sin(phase)
    return replace(pose, hip_flex=(amp * s, -amp * s),
                   knee_flex=(0.1 + 0.5 * max(0.0, -math.cos(phase)), 0.1 + 0.5 * max(0.0, math.cos(phase))))


def walk_turn(rng: np.random.Generator, fps: float = 30.0, seconds: float = 12.0) -> Iterator[Step]:
    subject = Subject.sample(rng)
    z = float(rng.uniform(2.3, 3.0))
    stage = _stage(rng, z + 0.5)
    hold = np.array([0.45 * subject.reach, -0.1, -0.1])
    a, n = unit(FORWARD + 0.3 * UP), unit(LEFT * 0.2 - UP)
    n = unit(n - (n @ a) * a)
    shapes = (HandPose.sample(rng, "open"), HandPose.sample(rng, "fist"))
    keys = [Key(0.0, hold, a, n, shapes[0]), Key(seconds / 2, hold, a, n, shapes[0]),
            Key(seconds / 2 + 0.4, hold, a, n, shapes[1]), Key(seconds, hold, a, n, shapes[1])]
    x_amp = float(rng.uniform(0.7, 1.1))
    for k in range(int(round(seconds * fps))):
        t = k / fps
        u = t / seconds
        x = x_amp * math.sin(2 * math.pi * u)  # across and back
        vx = math.cos(2 * math.pi * u)
        yaw = math.radians(60) * math.sin(4 * math.pi * u)
        pose = Pose(
            x=x,
            z=z + 0.3 * math.sin(2 * math.pi * u + 1.0),
            yaw=yaw,
            lean=0.03,
            right=arm_at(keys, t),
            left=relaxed_arm(subject, "left", swing=0.15 * math.sin(2 * math.pi * 1.8 * t)),
        )
        pose = _walk(pose, 2 * math.pi * 1.8 * t, 0.3 * abs(vx) + 0.05)
        yield Step(stage, [Person(subject, pose)], "walk_turn")


def _open_close_reaches(rng: np.random.Generator, subject: Subject, seconds: float) -> list[Key]:
    """Reaches to random spots in front, alternating open and closed, ~2 s each."""
    keys = []
    t = 0.0
    closed = False
    shapes = (HandPose.sample(rng, "open"), HandPose.sample(rng, "fist"))
    while t < seconds + 2:
        spot = np.array([rng.uniform(0.35, 0.8) * subject.reach, rng.uniform(-0.35, 0.2), rng.uniform(-0.4, 0.15)])
        a = unit(FORWARD + rng.normal(0, 0.3, 3))
        n = unit(-UP + rng.normal(0, 0.3, 3))
        n = unit(n - (n @ a) * a)
        keys.append(Key(t, spot, a, n, shapes[int(closed)]))
        t += float(rng.uniform(1.2, 2.2))
        closed = not closed
    return keys


def two_people(rng: np.random.Generator, fps: float = 30.0, seconds: float = 10.0) -> Iterator[Step]:
    subject, other = Subject.sample(rng, 0), Subject.sample(rng, 1)
    z = float(rng.uniform(2.0, 2.6))
    base = _body_pose(rng, z, yaw_deg=15, x=0.0)
    stage = _stage(rng, z + 1.5)
    keys = _open_close_reaches(rng, subject, seconds)
    side = 1.0 if rng.random() < 0.5 else -1.0
    for k in range(int(round(seconds * fps))):
        t = k / fps
        u = t / seconds
        me = replace(base, right=arm_at(keys, t))
        # The other person walks from one side, behind the user, to the other side and back.
        ox = side * 1.6 * math.cos(2 * math.pi * u)
        oz = z + 0.9 + 0.3 * math.sin(2 * math.pi * u)
        them = _walk(Pose(x=ox, z=oz, yaw=side * math.radians(80) * (1 if math.sin(2 * math.pi * u) > 0 else -1),
                          left=relaxed_arm(other, "left", swing=0.2 * math.sin(2 * math.pi * 1.7 * t)),
                          right=relaxed_arm(other, "right", swing=-0.2 * math.sin(2 * math.pi * 1.7 * t))),
                     2 * math.pi * 1.7 * t)
        yield Step(stage, [Person(subject, me), Person(other, them)], "two_people")


def dropouts(rng: np.random.Generator, fps: float = 30.0, seconds: float = 10.0) -> Iterator[Step]:
    subject = Subject.sample(rng)
    z = float(rng.uniform(2.0, 3.0))
    base = _body_pose(rng, z)
    stage = _stage(rng, z)
    keys = _open_close_reaches(rng, subject, seconds)
    n = int(round(seconds * fps))
    kind = np.zeros(n, dtype=np.int8)  # 0 ok, 1 depth zeros, 2 skeleton lost, 3 both, 4 not published
    k = int(rng.integers(15, 30))
    while k < n:
        what = int(rng.integers(1, 5))
        length = int(rng.integers(3, 12)) if what != 2 else int(rng.integers(5, 35))
        kind[k:k + length] = what
        k += length + int(rng.integers(20, 50))
    for k in range(n):
        t = k / fps
        yield Step(stage, [Person(subject, replace(base, right=arm_at(keys, t)))], "dropouts",
                   depth_dropout=bool(kind[k] in (1, 3)), skeleton_dropout=bool(kind[k] in (2, 3)),
                   skip=bool(kind[k] == 4))


_MAKERS = {"pick_and_place": pick_and_place, "gestures": gestures, "idle": idle, "walk_turn": walk_turn,
           "two_people": two_people, "dropouts": dropouts}


def steps(name: str, seed: int, fps: float = 30.0) -> Iterator[Step]:
    """The steps of a scenario (mix: all of them in turn with seeds seed, seed+1, ..., forever)."""
    if name == "mix":
        i = 0
        while True:
            for j, sub in enumerate(_MAKERS):
                yield from _MAKERS[sub](np.random.default_rng([seed, i, j]), fps)
            i += 1
    if name not in _MAKERS:
        raise ValueError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})")
    yield from _MAKERS[name](np.random.default_rng([seed, 0, list(_MAKERS).index(name)]), fps)


def play(
    name: str, seed: int = 0, sensor: Sensor | None = None, fps: float = 30.0, every: int = 1,
) -> Iterator[tuple[Frame, dict, Step]]:
    """Render a scenario: per frame the Frame, the GroundTruth fields (all but sensor_id, seq,
    stamp_ns, schema, v) and the Step (for its dropout/skip flags).

    every > 1 renders only every every-th step (the others are not yielded): a consumer sampling at
    fps / every gets the same motion at a fraction of the cost.
    """
    sensor = sensor or Sensor()
    rng = np.random.default_rng([seed, 1])
    skel = SkeletonModel(rng)
    stage, bg = None, None
    for i, step in enumerate(steps(name, seed, fps)):
        if i % every:
            continue
        if step.stage is not stage:
            stage, bg = step.stage, Background.of(step.stage, sensor)
            skel = SkeletonModel(rng, first_id=skel._next_id)  # a new scene: new people, new ids
        scene = stage.with_people(step.people)
        frame = render_frame(scene, sensor, rng, skel, background=bg, dropout=step.skeleton_dropout,
                             moving_boxes=step.extra_boxes)
        if step.depth_dropout:
            frame.depth[:] = 0
        yield frame, truth_of(step, frame, skel), step


def truth_of(step: Step, frame: Frame, skel: SkeletonModel) -> dict:
    """GroundTruth fields of one rendered step."""
    c = step.controller
    if c < 0 or c >= len(step.people):
        return {"scenario": step.scenario, "body_id": -1, "hand": "unknown", "hand_pose": "none", "transition": False,
                "gesture": step.gesture, "gesture_phase": float(step.gesture_phase), "joints": {},
                "users": len(step.people), "dropout": bool(step.depth_dropout or step.skeleton_dropout or step.skip)}
    bid = skel.body_id(c)
    reported = any(b["body_id"] == bid for b in frame.bodies)
    shape = step.people[c].pose.right.shape if step.people[c].pose.right is not None else relaxed_arm(
        step.people[c].subject, "right").shape
    return {
        "scenario": step.scenario,
        "body_id": bid if reported else -1,
        "hand": shape.label,
        "hand_pose": shape.kind,
        "transition": shape.kind == "half",
        "gesture": step.gesture,
        "gesture_phase": float(step.gesture_phase),
        "joints": {n: [float(v) for v in p] for n, p in frame.joints[c].items()},
        "users": len(step.people),
        "dropout": bool(step.depth_dropout or step.skeleton_dropout or step.skip),
    }


def contact_sheet(name: str, seed: int, path: str, every: int = 15, count: int = 16) -> None:
    """PNG of every `every`-th frame of a scenario: depth, reported hand joints, and the truth line."""
    import cv2

    sensor = Sensor()
    tiles = []
    for i, (frame, truth, _) in enumerate(play(name, seed, sensor)):
        if i % every:
            continue
        d = frame.depth.astype(np.float32)
        img = cv2.cvtColor(np.where(d > 0, 255 - (d - 800) / 3200 * 255, 0).clip(0, 255).astype(np.uint8),
                           cv2.COLOR_GRAY2BGR)
        for b in frame.bodies:
            u, v = sensor.project(np.array(b["joints"]["hand_right"]))
            if np.isfinite(u) and np.isfinite(v):
                cv2.circle(img, (int(u), int(v)), 6, (0, 0, 255), 2)
        flags = ("T" if truth["transition"] else "") + ("D" if truth["dropout"] else "")
        text = (f"{i} {truth['hand']}/{truth['hand_pose']} {truth['gesture']} {truth['gesture_phase']:.2f} "
                f"id{truth['body_id']} {flags}")
        cv2.putText(img, text, (6, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 255, 255), 2)
        tiles.append(cv2.resize(img, (320, 240)))
        if len(tiles) == count:
            break
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    cv2.imwrite(path, np.vstack([np.hstack(tiles[i:i + 4]) for i in range(0, len(tiles), 4)]))


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="contact sheet of a scenario")
    ap.add_argument("scenario", choices=SCENARIOS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=15)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    contact_sheet(a.scenario, a.seed, a.out, a.every)

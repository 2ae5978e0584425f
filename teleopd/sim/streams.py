"""Continuous simulated gesture streams: gestures with idle gaps, with ground truth.

Used by the gesture training and evaluation tools, not by the daemon. One stream = one seeded subject
standing somewhere in view (position, distance, yaw, camera height and pitch, back wall) who
alternates idle standing with gestures of paper 2 at 0.6–1.6× speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np

from .body import Pose, Subject
from .gestures import GESTURES, GestureSpec, gesture_pose
from .scene import Background, Person, Scene, render_frame
from .sensor import Sensor
from .skeleton import SkeletonModel

FPS = 30.0
COMMANDS = tuple(g for g in GESTURES if g != "stand")


@dataclass(frozen=True)
class StreamFrame:
    """One frame of a stream with its truth."""

    index: int
    stamp_s: float
    depth: np.ndarray
    joints: dict | None  # the tracker's first body (None while the body is lost)
    label: str  # gesture being performed, "stand" between gestures
    segment: int  # index of the gesture segment this frame is in, -1 when idle


@dataclass(frozen=True)
class StreamPlan:
    """Who, where and what: the script of one stream."""

    subject: Subject
    base: Pose
    scene: Scene
    items: tuple[tuple[float, GestureSpec | None], ...]  # (start second, gesture) ; None = idle filler
    duration_s: float
    bases: tuple[Pose, ...] = ()  # where the user stands for each item; they drift there while idle

    def base_at(self, t: float) -> Pose:
        """The standing pose at time t: fixed during a gesture, drifting smoothly between gestures."""
        if not self.bases:
            return self.base
        segs = self.segments()
        for k, (_, start, _) in enumerate(segs):
            if t < start:
                if k == 0:
                    return self.bases[0]
                prev_end = segs[k - 1][2]
                # move during the middle 60% of the gap: still at both ends, as people settle
                u = min(max((t - prev_end) / max(start - prev_end, 1e-6) * 1 / 0.6 - 0.2 / 0.6, 0.0), 1.0)
                return _lerp_pose(self.bases[k - 1], self.bases[k], u * u * (3 - 2 * u))
            if t <= segs[k][2]:
                return self.bases[k]
        return self.bases[-1]

    def segments(self) -> list[tuple[str, float, float]]:
        """(label, start_s, end_s) of every performed gesture."""
        return [(g.label, t, t + g.duration) for t, g in self.items if g is not None]


def _lerp_pose(a: Pose, b: Pose, w: float) -> Pose:
    return replace(a, x=a.x + w * (b.x - a.x), z=a.z + w * (b.z - a.z), yaw=a.yaw + w * (b.yaw - a.yaw),
                   lean=a.lean + w * (b.lean - a.lean))


def plan_stream(
    seed: int,
    subject_id: int,
    n_gestures: int,
    idle_s: tuple[float, float] = (1.5, 4.0),
    labels: tuple[str, ...] = COMMANDS,
) -> StreamPlan:
    """A seeded random script: idle gaps of idle_s seconds between n_gestures random gestures."""
    rng = np.random.default_rng([seed, subject_id])
    subject = Subject.sample(np.random.default_rng([7919, subject_id]), subject_id)  # identity from the id only
    z = float(rng.uniform(1.6, 3.4))
    half_width = 0.35 * z  # keep the whole reach in view
    base = Pose(x=float(rng.uniform(-half_width, half_width)), z=z, yaw=float(rng.uniform(-0.5, 0.5)))
    scene = Scene(
        people=[], camera_height=float(rng.uniform(0.8, 1.3)), camera_pitch=float(rng.uniform(-0.05, 0.15)),
        back_wall_z=float(rng.uniform(z + 0.8, z + 2.5)),
        side_wall_x=float(rng.choice([-1, 1]) * rng.uniform(1.6, 2.5)) if rng.random() < 0.3 else None,
    )
    items: list[tuple[float, GestureSpec | None]] = []
    bases: list[Pose] = []
    t = float(rng.uniform(*idle_s))
    order = [labels[i % len(labels)] for i in rng.permutation(max(n_gestures, len(labels)))][:n_gestures]
    for label in order:
        spec = GestureSpec.sample(rng, label)
        items.append((t, spec))
        # between gestures the user turns and shifts a little: each gesture is seen from its own view
        bases.append(replace(base, x=base.x + float(rng.uniform(-0.15, 0.15)),
                             z=float(np.clip(base.z + rng.uniform(-0.2, 0.2), 1.7, 3.5)),
                             yaw=float(np.clip(base.yaw + rng.uniform(-0.3, 0.3), -0.6, 0.6)),
                             lean=float(rng.uniform(0.0, 0.1))))
        t += spec.duration + float(rng.uniform(*idle_s))
    return StreamPlan(subject, bases[0] if bases else base, scene, tuple(items), t, tuple(bases))


def _stand_spec(seed: int) -> GestureSpec:
    return GestureSpec("stand", jitter=(seed * 1e-3 % 0.05, 0.0, 0.0))


def body_roi(joints: dict, sensor: Sensor, box_of: Callable, margin: float = 0.25) -> tuple[int, int, int, int]:
    """Pixel window holding box_of(joints) (a metric box: x, y, z, side) with a margin."""
    box = box_of({k: list(map(float, v)) for k, v in joints.items()})
    assert box is not None
    half_u = 0.5 * box.side * (1 + margin) * sensor.fx / box.z
    half_v = 0.5 * box.side * (1 + margin) * sensor.fy / box.z
    u = sensor.fx * box.x / box.z + sensor.cx
    v = sensor.fy * box.y / box.z + sensor.cy
    return (max(0, int(u - half_u)), max(0, int(v - half_v)),
            min(sensor.width, int(u + half_u) + 1), min(sensor.height, int(v + half_v) + 1))


def render_stream(
    plan: StreamPlan, seed: int, sensor: Sensor | None = None, box_of: Callable | None = None, step: int = 1,
) -> Iterator[StreamFrame]:
    """Render the plan frame by frame (depth with sensor noise, tracker skeleton, truth).

    box_of (joints -> the recognizer's metric body box) renders and noises only the window around
    that box at every place the user stands, leaving the rest of the frame 0: the same crops at a
    fraction of the cost. step > 1 renders only every step-th frame (a 15 Hz recognizer skips the others).
    """
    sensor = sensor or Sensor()
    roi = None
    rng = np.random.default_rng([seed, plan.subject.subject_id, 1])
    tracker = SkeletonModel(rng)
    background = Background.of(plan.scene, sensor)
    stand = _stand_spec(seed)
    n = int(math.ceil(plan.duration_s * FPS))
    segments = plan.segments()
    k = 0  # next segment
    for i in range(0, n, step):
        t = i / FPS
        while k < len(segments) and t > segments[k][2]:
            k += 1
        active = k < len(segments) and segments[k][1] <= t <= segments[k][2]
        base = plan.base_at(t)
        if active:
            spec = next(g for s, g in plan.items if g is not None and s == segments[k][1])
            pose, _ = gesture_pose(plan.subject, base, spec, t - segments[k][1])
            # the idle sway goes on under the gesture, so the body is never perfectly still
            sway, _ = gesture_pose(plan.subject, base, stand, t)
            pose = replace(pose, x=sway.x, lean=sway.lean, left=sway.left)
        else:
            pose, _ = gesture_pose(plan.subject, base, stand, t)
        scene = replace(plan.scene, people=[Person(plan.subject, pose)])
        if box_of is not None and roi is None:
            rois = []
            for b in plan.bases or (plan.base,):
                joints0 = replace(plan.scene, people=[Person(plan.subject, b)]).people_in_camera(solids=False)[0][0]
                rois.append(body_roi(joints0, sensor, box_of))
            r = np.array(rois)
            roi = (int(r[:, 0].min()), int(r[:, 1].min()), int(r[:, 2].max()), int(r[:, 3].max()))
        frame = render_frame(scene, sensor, rng, skeleton=tracker, background=background, roi=roi)
        depth = frame.depth
        if roi is not None:
            depth = np.zeros((sensor.height, sensor.width), np.uint16)
            depth[roi[1]:roi[3], roi[0]:roi[2]] = frame.depth
        joints = frame.bodies[0]["joints"] if frame.bodies else None
        yield StreamFrame(i, t, depth, joints, segments[k][0] if active else "stand", k if active else -1)

"""The six command gestures of paper 2, performed with the right hand, as body poses over time.

Definitions (body frame: forward, left, up; all with the RIGHT hand, starting and ending with the
arm relaxed at the side; a gesture is raise 25% · perform 50% · lower 25% of its duration):
  circle       the hand (index extended) draws one vertical circle in front of the body, in the
               frontal plane, start at the bottom, either direction; radius 0.15–0.29 m
  point_left   the arm crosses the body and points to the user's LEFT (palm down), holds
  point_right  the arm is raised to the front-right and points to the user's RIGHT, holds
  stop         the arm is raised forward at shoulder height, palm facing forward (fingers up), holds
  turn_around  the hand, raised beside the head with the index up, traces two small horizontal
               circles (the "turn around / wind up" signal)
  stand        standing still: arms relaxed, slight postural sway (phase 0 throughout)
Base durations at speed 1 (s): circle 2.2, point_left 1.6, point_right 1.5, stop 1.4, turn_around
2.4, stand 1.5; the actual duration is base / speed (0.6–1.6× in the datasets).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .body import FORWARD, LEFT, UP, ArmPose, Pose, Subject, relaxed_arm
from .hand import HandPose
from .vec import unit

GESTURES = ("circle", "point_left", "point_right", "stop", "turn_around", "stand")
BASE_DURATION = {"circle": 2.2, "point_left": 1.6, "point_right": 1.5, "stop": 1.4, "turn_around": 2.4, "stand": 1.5}
_SWIVEL = {"circle": 0.45, "point_left": 0.1, "point_right": 0.9, "stop": 0.5, "turn_around": 1.1, "stand": 0.2}


@dataclass(frozen=True)
class GestureSpec:
    """One performance: label, speed factor, amplitude factor and small per-performance variations."""

    label: str
    speed: float = 1.0  # 0.6–1.6
    amplitude: float = 1.0  # 0.7–1.3
    clockwise: bool = False  # circle / turn_around direction
    jitter: tuple[float, float, float] = (0.0, 0.0, 0.0)  # offset of the key hand position (m), body frame
    shape: HandPose | None = None  # hand shape while performing (default by gesture)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last moving frame."""
        return BASE_DURATION[self.label] / self.speed

    @staticmethod
    def sample(rng: np.random.Generator, label: str) -> "GestureSpec":
        kind = "open" if label in ("stop", "stand") else "point"
        return GestureSpec(label, float(rng.uniform(0.6, 1.6)), float(rng.uniform(0.7, 1.3)), bool(rng.random() < 0.5),
                           tuple(rng.normal(0, 0.03, 3)), HandPose.sample(rng, kind))


def _smooth(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


def _key(subject: Subject, spec: GestureSpec, u: float):
    """Hand position rel. shoulder, finger direction and palm normal at progress u ∈ [0, 1] of the perform part."""
    Rh = subject.reach + 0.5 * subject.hand.palm_length
    amp = spec.amplitude
    j = np.asarray(spec.jitter)
    sgn = -1.0 if spec.clockwise else 1.0
    if spec.label == "stop":
        tremor = 0.004 * math.sin(2 * math.pi * 3 * u)
        return (np.array([0.86 * Rh, -0.05, 0.04 + 0.12 * amp + tremor]) + j, UP.copy(), FORWARD.copy())
    if spec.label == "point_right":
        return (np.array([0.45 * Rh, -0.78 * Rh, 0.05 + 0.1 * amp]) + j, unit(-0.9 * LEFT + 0.4 * FORWARD), -UP)
    if spec.label == "point_left":
        return (np.array([0.58 * Rh, 0.64 * Rh, 0.02 + 0.06 * amp]) + j, unit(0.9 * LEFT + 0.3 * FORWARD), -UP)
    if spec.label == "circle":
        r = 0.22 * amp
        th = -math.pi / 2 + sgn * 2 * math.pi * u
        c = np.array([0.62 * Rh, -0.2 * Rh, -0.02])
        pos = c + r * (math.cos(th) * LEFT + math.sin(th) * UP) + j
        return pos, unit(FORWARD + 0.6 * UP), unit(-UP + 0.6 * FORWARD)
    if spec.label == "turn_around":
        r = 0.09 * amp
        th = sgn * 4 * math.pi * u
        c = np.array([0.35 * Rh, -0.2 * Rh, 0.42 * Rh])
        pos = c + r * (math.cos(th) * FORWARD + math.sin(th) * LEFT) + j
        return pos, unit(UP + 0.2 * FORWARD), unit(FORWARD - 0.2 * UP)
    raise ValueError(spec.label)


def _blend_arm(rest: ArmPose, pos, a, n, w: float, shape: HandPose, swivel: float) -> ArmPose:
    hand = (1 - w) * rest.hand_rel + w * pos
    aa = unit((1 - w) * rest.fingers + w * a)
    nn = (1 - w) * rest.palm + w * n
    nn = unit(nn - (nn @ aa) * aa)
    return ArmPose(hand, aa, nn, HandPose.blend(rest.shape, shape, w) if w < 1 else shape,
                   (1 - w) * rest.swivel + w * swivel)


def gesture_pose(subject: Subject, base: Pose, spec: GestureSpec, t: float) -> tuple[Pose, float]:
    """Pose at time t (s) since the gesture began, and the gesture phase in [0, 1] (0 for stand).

    Before 0 and after the duration the arm rests (the caller pads with standing frames).
    """
    T = spec.duration
    phase = min(max(t / T, 0.0), 1.0)
    rest = relaxed_arm(subject, "right")
    if spec.label == "stand":
        sway = 0.012 * math.sin(2 * math.pi * 0.35 * t + spec.jitter[0] * 50)
        pose = replace(base, x=base.x + sway, lean=base.lean + 0.01 * math.sin(2 * math.pi * 0.25 * t),
                       right=relaxed_arm(subject, "right", swing=0.04 * math.sin(2 * math.pi * 0.4 * t)),
                       left=relaxed_arm(subject, "left", swing=0.03 * math.sin(2 * math.pi * 0.33 * t + 1)))
        return pose, 0.0
    shape = spec.shape or HandPose()
    if phase <= 0.0 or phase >= 1.0:
        return replace(base, right=rest), phase if 0 < phase < 1 else 0.0
    if phase < 0.25:
        w, u = _smooth(phase / 0.25), 0.0
    elif phase <= 0.75:
        w, u = 1.0, (phase - 0.25) / 0.5
    else:
        w, u = _smooth((1.0 - phase) / 0.25), 1.0
    pos, a, n = _key(subject, spec, u)
    return replace(base, right=_blend_arm(rest, pos, a, n, w, shape, _SWIVEL[spec.label])), phase

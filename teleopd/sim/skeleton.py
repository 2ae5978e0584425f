"""Skeleton tracker error model: what a Kinect v1 body tracker reports, given the true joints.

Per body (stateful over frames, 30 fps):
- joint jitter: a first-order autoregressive offset per joint (temporally correlated like a real
  tracker's wobble), stationary sigma 1 cm (torso) to 3 cm (hands, feet);
- hand-joint errors: episodes in which a hand joint sits 3–8 cm off the real hand, mostly pulled
  back along the forearm (the tracker's hand falls on the wrist or forearm);
- brief body loss: episodes with no body reported; after a loss the body usually returns with a
  new body id (as a real tracker re-acquiring a user);
- users with their back to the sensor (|yaw| > 100°) get left and right swapped (Kinect v1 assumes
  a frontal user);
- bodies not in view (pelvis outside the image or beyond range) are not reported.
A single frame (datasets) draws from the stationary distribution: `SkeletonModel.single()`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..messages import JOINT_NAMES
from .sensor import Sensor

_SIGMA = {  # stationary jitter per joint (m)
    "hip_center": 0.01, "spine": 0.01, "shoulder_center": 0.01, "head": 0.012,
    "shoulder_left": 0.012, "shoulder_right": 0.012, "elbow_left": 0.018, "elbow_right": 0.018,
    "wrist_left": 0.022, "wrist_right": 0.022, "hand_left": 0.025, "hand_right": 0.025,
    "hip_left": 0.012, "hip_right": 0.012, "knee_left": 0.02, "knee_right": 0.02,
    "ankle_left": 0.025, "ankle_right": 0.025, "foot_left": 0.03, "foot_right": 0.03,
}
SIGMA = np.array([_SIGMA[n] for n in JOINT_NAMES])
_SWAP = [JOINT_NAMES.index(n.replace("left", "#").replace("right", "left").replace("#", "right")) for n in JOINT_NAMES]


@dataclass
class SkeletonParams:
    """Rates are per frame at 30 fps; durations in frames."""

    jitter_scale: float = 1.0
    rho: float = 0.8  # frame-to-frame correlation of the jitter
    hand_error_rate: float = 0.006
    hand_error_frames: tuple[int, int] = (5, 25)
    hand_error_m: tuple[float, float] = (0.03, 0.08)
    loss_rate: float = 0.002
    loss_frames: tuple[int, int] = (3, 20)
    new_id_after_loss_p: float = 0.7
    single_hand_error_p: float = 0.1  # probability of a hand-joint error in a single-frame draw


@dataclass
class _Track:
    body_id: int
    jitter: np.ndarray
    hand_err: dict = field(default_factory=dict)  # side -> (offset (3,), frames left)
    lost: int = 0  # frames of tracking loss left
    absent: bool = False  # not reported in the previous frame


class SkeletonModel:
    """Turns true joints of each person into reported bodies, frame after frame."""

    def __init__(self, rng: np.random.Generator, params: SkeletonParams | None = None, first_id: int = 1):
        self.rng = rng
        self.p = params or SkeletonParams()
        self._tracks: dict[int, _Track] = {}
        self._next_id = first_id

    def _new_id(self) -> int:
        bid = self._next_id
        self._next_id += 1
        return bid

    def body_id(self, person: int) -> int:
        """Body id under which a person was reported in the last step (-1 if not reported)."""
        t = self._tracks.get(person)
        return -1 if t is None or t.absent else t.body_id

    def step(self, people: list[tuple[int, dict[str, np.ndarray], float]], sensor: Sensor,
             dropout: bool = False) -> list[dict]:
        """Bodies for one frame. people: (person index, true joints in the optical frame, yaw rad).

        dropout=True forces every body lost this frame (scripted sensor dropouts).
        """
        p, rng = self.p, self.rng
        bodies = []
        for person, joints, yaw in people:
            tr = self._tracks.get(person)
            if tr is None:
                tr = self._tracks[person] = _Track(self._new_id(), rng.normal(0, 1, (20, 3)) * SIGMA[:, None])
            visible = not dropout and _in_view(joints, sensor)
            if tr.lost > 0:
                tr.lost -= 1
            elif visible and rng.random() < p.loss_rate:
                tr.lost = int(rng.integers(p.loss_frames[0], p.loss_frames[1] + 1))
            if not visible or tr.lost > 0:
                tr.absent = True
                continue
            if tr.absent:  # re-acquired after a loss, a dropout or leaving the view
                tr.absent = False
                if rng.random() < p.new_id_after_loss_p:
                    tr.body_id = self._new_id()
            a = p.rho
            tr.jitter = a * tr.jitter + math.sqrt(1 - a * a) * rng.normal(0, 1, (20, 3)) * SIGMA[:, None]
            bodies.append({"body_id": tr.body_id, "joints": self._report(joints, yaw, tr)})
        return bodies

    def _report(self, joints, yaw, tr: _Track, hand_error_rate: float | None = None) -> dict[str, list[float]]:
        p, rng = self.p, self.rng
        rate = p.hand_error_rate if hand_error_rate is None else hand_error_rate
        P = np.stack([joints[n] for n in JOINT_NAMES]) + tr.jitter * p.jitter_scale
        for side in ("right", "left"):
            err = tr.hand_err.get(side)
            if err is None and rng.random() < rate:
                err = (_hand_offset(rng, joints, side, p), int(rng.integers(*p.hand_error_frames)))
            if err is not None:
                off, left = err
                P[JOINT_NAMES.index(f"hand_{side}")] += off
                if left > 1:
                    tr.hand_err[side] = (off, left - 1)
                else:
                    tr.hand_err.pop(side, None)
        if abs(math.remainder(yaw, 2 * math.pi)) > math.radians(100):
            P = P[_SWAP]
        return {n: [float(c) for c in P[i]] for i, n in enumerate(JOINT_NAMES)}

    def single(self, joints: dict[str, np.ndarray], yaw: float = 0.0) -> tuple[dict[str, list[float]], bool]:
        """One independent frame's report of one body, and whether its right hand joint is in error."""
        tr = _Track(1, self.rng.normal(0, 1, (20, 3)) * SIGMA[:, None])
        hand_error = bool(self.rng.random() < self.p.single_hand_error_p)
        if hand_error:
            tr.hand_err["right"] = (_hand_offset(self.rng, joints, "right", self.p), 2)
        return self._report(joints, yaw, tr, hand_error_rate=0.0), hand_error


def _hand_offset(rng, joints, side, p: SkeletonParams) -> np.ndarray:
    """A hand-joint error: mostly back along the forearm, plus a sideways part."""
    fore = joints[f"hand_{side}"] - joints[f"elbow_{side}"]
    fore = fore / (np.linalg.norm(fore) + 1e-9)
    mag = rng.uniform(*p.hand_error_m)
    side_dir = rng.normal(0, 1, 3)
    side_dir -= (side_dir @ fore) * fore
    side_dir /= np.linalg.norm(side_dir) + 1e-9
    return -fore * mag * rng.uniform(0.6, 1.0) + side_dir * mag * rng.uniform(0.0, 0.6)


def _in_view(joints, sensor: Sensor) -> bool:
    hc = joints["hip_center"]
    sc = joints["shoulder_center"]
    for j in (hc, sc):
        if not (sensor.min_range_m * 0.9 < j[2] < sensor.max_range_m + 0.3):
            return False
    u, v = sensor.project(sc)
    return -0.05 * sensor.width < u < 1.05 * sensor.width and -0.2 * sensor.height < v < 1.05 * sensor.height

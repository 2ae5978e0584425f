"""Motion representation of paper 2 (eq. 1): weighted shadows of frame differences, cut around the body."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

SIZE = 100  # side of the body crop and of the motion image (paper 2 §III: 100×100)

# Joints whose depth stands for "the body's depth": the torso moves least during a gesture.
TORSO = ("hip_center", "spine", "shoulder_center")
# Metric box around the body, in units of the skeleton's torso length (hip_center → head):
# a stretched arm reaches about 1.4 torso lengths sideways, the feet about 1.6 below the hip.
BOX_SIDE_TORSOS = 3.0
BOX_CENTER_UP_TORSOS = 0.35  # box centre above hip_center, so raised hands stay inside
# Depth band kept around the body depth (metres): nearer is brighter, the background is 0.
NEAR_M = 0.9
FAR_M = 0.4
# How fast the crop box follows the skeleton: smooths 1–3 cm joint jitter (which would otherwise
# draw the whole silhouette into every difference image) while still following a walking user.
BOX_SMOOTHING = 0.15
BOX_RESET_FRACTION = 0.25  # box centre jumping further than this × side: re-seat it at once


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the depth camera (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float


@dataclass(frozen=True)
class BodyBox:
    """Square metric box around the body: centre (metres, camera frame), side (metres), body depth."""

    x: float
    y: float
    z: float
    side: float


def as_intrinsics(value: Any) -> Intrinsics:
    """Intrinsics from an object with fx, fy, cx, cy, a mapping, or a 4-sequence."""
    if isinstance(value, Intrinsics):
        return value
    if isinstance(value, Mapping):
        return Intrinsics(*(float(value[k]) for k in ("fx", "fy", "cx", "cy")))
    if all(hasattr(value, k) for k in ("fx", "fy", "cx", "cy")):
        return Intrinsics(*(float(getattr(value, k)) for k in ("fx", "fy", "cx", "cy")))
    fx, fy, cx, cy = (float(v) for v in value)
    return Intrinsics(fx, fy, cx, cy)


def body_box(joints: Mapping[str, Sequence[float]]) -> BodyBox | None:
    """Metric box around the body from the skeleton, or None when the skeleton is unusable."""
    try:
        hip = np.asarray(joints["hip_center"], dtype=np.float64)
        head = np.asarray(joints["head"], dtype=np.float64)
        z = float(np.median([float(joints[j][2]) for j in TORSO]))
    except (KeyError, IndexError, TypeError, ValueError):
        return None
    torso = float(np.linalg.norm(head - hip))
    if not (np.isfinite(torso) and np.isfinite(z)) or z <= 0.1 or torso < 0.2:
        return None
    up = (head - hip) / torso  # the body's up (≈ −y), so a tilted sensor still centres on the body
    centre = hip + up * (BOX_CENTER_UP_TORSOS * torso)
    return BodyBox(float(centre[0]), float(centre[1]), z, BOX_SIDE_TORSOS * torso)


def body_crop(depth: np.ndarray, intrinsics: Any, box: BodyBox, size: int = SIZE) -> np.ndarray:
    """size×size float32 frame in [0, 1] of the body: depth relative to the body's, nearer brighter."""
    k = as_intrinsics(intrinsics)
    # Project the metric box at the body's depth: the crop then covers the same part of the
    # person at any distance, and resizing to `size` removes the scale.
    u = k.fx * box.x / box.z + k.cx
    v = k.fy * box.y / box.z + k.cy
    half_u = 0.5 * k.fx * box.side / box.z
    half_v = 0.5 * k.fy * box.side / box.z
    # Sub-pixel affine warp (no integer rounding): a still body gives a still crop.
    sx = (2 * half_u) / size
    sy = (2 * half_v) / size
    m = np.array([[sx, 0.0, u - half_u + 0.5 * sx - 0.5], [0.0, sy, v - half_v + 0.5 * sy - 0.5]])
    d = depth.astype(np.float32) * np.float32(1e-3)
    # Nearest neighbour keeps "no reading" (0) from blending into false depths at edges;
    # pixels outside the image read as 0 (no reading) too.
    crop = cv2.warpAffine(
        d, m, (size, size), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT, borderValue=0.0,
    )
    rel = (box.z + FAR_M - crop) / (NEAR_M + FAR_M)  # 1 at NEAR_M in front of the body, 0 at FAR_M behind
    out = np.where((crop > 0) & (rel > 0), np.minimum(rel, 1.0), 0.0).astype(np.float32)
    # A 3×3 median removes single-pixel holes and edge jitter of the sensor, which would otherwise
    # light up as motion in every difference image even when the user stands still.
    return cv2.medianBlur(out, 3)


def shadow_weights(t: int, n: int | None = None) -> np.ndarray:
    """Weighted shadow Ws = i/t for the last n ≤ t differences, oldest first (newest weighs 1)."""
    n = t if n is None else n
    return (np.arange(t - n + 1, t + 1, dtype=np.float32) / np.float32(t))


def to_uint8(m: np.ndarray) -> np.ndarray:
    """Scale a motion sum to 8 bits: a full-contrast change in the newest frame is 255."""
    # A fixed scale (not per-image max) so idle noise stays dark instead of being stretched to white.
    return (np.clip(m, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def motion_image(frames: np.ndarray, t: int | None = None) -> np.ndarray:
    """Eq. 1 on pre-cut frames (N, H, W) in [0, 1]: Σ_{i=1..N-1} |F(i-1) − F(i)| · i/t, as uint8."""
    frames = np.asarray(frames, dtype=np.float32)
    diffs = np.abs(np.diff(frames, axis=0))  # (N-1, H, W), diffs[i-1] = |F(i-1) - F(i)|
    t = len(diffs) if t is None else t
    diffs = diffs[-t:]
    w = shadow_weights(t, len(diffs))
    return to_uint8(np.tensordot(w, diffs, axes=1))


def clip_motion_image(
    depths: Sequence[np.ndarray],
    intrinsics: Any,
    skeletons: Sequence[Mapping[str, Sequence[float]] | None],
    t: int | None = None,
) -> np.ndarray:
    """Motion image of a whole clip (depth + skeleton per frame) through the same path as the live stream."""
    imager = MotionImager(t if t is not None else max(1, len(depths) - 1))
    for depth, joints in zip(depths, skeletons, strict=True):
        imager.push(depth, intrinsics, joints)
    return imager.image()


class MotionImager:
    """Sliding motion image over a live stream: a ring of body crops' differences, eq. 1 per query."""

    def __init__(self, t: int, size: int = SIZE):
        if t < 1:
            raise ValueError(f"memory size t must be >= 1, got {t}")
        self.t = t
        self.size = size
        self._diffs = np.zeros((t, size, size), dtype=np.float32)  # ring, slot `_head` is the oldest
        self._head = 0
        self._count = 0  # differences held, ≤ t
        self._prev: np.ndarray | None = None
        self._box: BodyBox | None = None

    @property
    def box(self) -> BodyBox | None:
        """The smoothed body box currently used to cut frames."""
        return self._box

    @property
    def filled(self) -> int:
        """Differences held (t when the window is full)."""
        return self._count

    def reset(self) -> None:
        """Forget the window (the body was lost)."""
        self._diffs[:] = 0
        self._head = 0
        self._count = 0
        self._prev = None
        self._box = None

    def _follow(self, joints: Mapping[str, Sequence[float]] | None) -> BodyBox | None:
        seen = body_box(joints) if joints is not None else None
        if seen is None:
            return self._box  # hold the last box through brief skeleton loss
        old = self._box
        if old is None or abs(seen.x - old.x) + abs(seen.y - old.y) > BOX_RESET_FRACTION * old.side:
            return seen
        a = BOX_SMOOTHING
        return BodyBox(*(o + a * (s - o) for o, s in zip(
            (old.x, old.y, old.z, old.side), (seen.x, seen.y, seen.z, seen.side), strict=True)))

    def push(self, depth: np.ndarray, intrinsics: Any, joints: Mapping[str, Sequence[float]] | None) -> bool:
        """Add one frame; False (and the window restarts) when no body box is known yet."""
        box = self._follow(joints)
        if box is None:
            self.reset()
            return False
        if self._box is not None and box is not self._box and _jumped(self._box, box):
            self.reset()  # a re-seated box would draw the whole body as motion
        self._box = box
        frame = body_crop(depth, intrinsics, box, self.size)
        if self._prev is not None:
            self.push_difference(np.abs(self._prev - frame))
        self._prev = frame
        return True

    def push_difference(self, diff: np.ndarray) -> None:
        """Add one difference image |F(i-1) − F(i)| directly (tests, pre-cut frames)."""
        self._diffs[self._head] = diff
        self._head = (self._head + 1) % self.t
        self._count = min(self._count + 1, self.t)

    def sum(self) -> np.ndarray:
        """Σ |F(i-1) − F(i)| · i/t over the window as float32 (newest difference weighs 1)."""
        # Weights rolled to the ring's order: the slot just written (head-1) is the newest.
        w = np.zeros(self.t, dtype=np.float32)
        order = (self._head + np.arange(self.t)) % self.t  # oldest → newest
        w[order[self.t - self._count:]] = shadow_weights(self.t, self._count)
        return (w @ self._diffs.reshape(self.t, -1)).reshape(self.size, self.size)

    def image(self) -> np.ndarray:
        """The current motion image, uint8 size×size."""
        return to_uint8(self.sum())


def _jumped(old: BodyBox, new: BodyBox) -> bool:
    return abs(new.x - old.x) + abs(new.y - old.y) > BOX_RESET_FRACTION * old.side

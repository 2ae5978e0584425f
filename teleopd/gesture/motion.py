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
# The crop box holds still while the skeleton stays within this distance of it (metres) and
# follows only beyond: 1–3 cm joint jitter moving the box would draw the whole silhouette into
# every difference image, a user who walks away is still followed.
BOX_DEADBAND_M = 0.06
BOX_RESET_FRACTION = 0.25
# Per-pixel changes below this (of the [0, 1] body frame) are sensor noise, not motion: eq. 1 sums
# t differences, so even faint edge flicker of a still user would add up to a bright silhouette.
NOISE_FLOOR = 0.06  # box centre jumping further than this × side: re-seat it at once
MAX_BOX_IMAGES = 4  # a projected body box wider or taller than this many images is not a body in view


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
    h, w = depth.shape
    # Absurd finite inputs (a body at 1e30 m, intrinsics at 1e300) must not size the box: one that misses the
    # image reads nothing (the same all-zero frame the cut would give), one wider or taller than MAX_BOX_IMAGES
    # images is not a body in view. NaN fails every comparison, so it lands here too.
    if not (0 <= half_u <= MAX_BOX_IMAGES * w and 0 <= half_v <= MAX_BOX_IMAGES * h
            and u + half_u > 0 and u - half_u < w and v + half_v > 0 and v - half_v < h):
        return np.zeros((size, size), dtype=np.float32)
    u0, u1 = int(round(u - half_u)), int(round(u + half_u))
    v0, v1 = int(round(v - half_v)), int(round(v + half_v))
    if u1 - u0 < 2 or v1 - v0 < 2:
        return np.zeros((size, size), dtype=np.float32)
    roi = np.zeros((v1 - v0, u1 - u0), dtype=np.uint16)  # outside the image reads "no reading"
    su0, sv0, su1, sv1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    if su0 < su1 and sv0 < sv1:
        roi[sv0 - v0:sv1 - v0, su0 - u0:su1 - u0] = depth[sv0:sv1, su0:su1]
    # Depth relative to the body's: 1 at NEAR_M in front of it, 0 at FAR_M behind it and beyond.
    near_mm = (box.z - NEAR_M) * 1000.0
    span_mm = (NEAR_M + FAR_M) * 1000.0
    rel = (255.0 / span_mm) * (span_mm - (roi.astype(np.float32) - near_mm))
    g = np.clip(rel, 0.0, 255.0).astype(np.uint8)
    g[roi == 0] = 0
    # At the sensor's resolution a 3×3 median removes single-pixel holes and edge jitter, then area
    # averaging down to size×size turns sub-pixel body sway into small differences instead of
    # full-contrast edge flips that would light up the silhouette in every motion image.
    g = cv2.medianBlur(g, 3)
    return cv2.resize(g, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32) * np.float32(1 / 255)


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
        if old is None or _jumped(old, seen):
            return seen
        return BodyBox(*(_deadband(o, n, BOX_DEADBAND_M) for o, n in zip(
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
            diff = np.abs(self._prev - frame)
            diff[diff < NOISE_FLOOR] = 0.0
            self.push_difference(diff)
        self._prev = frame
        return True

    def push_difference(self, diff: np.ndarray) -> None:
        """Add one difference image |F(i-1) − F(i)| directly (tests, pre-cut frames)."""
        self._diffs[self._head] = diff
        self._head = (self._head + 1) % self.t
        self._count = min(self._count + 1, self.t)

    def sum(self, memory: int | None = None) -> np.ndarray:
        """Σ |F(i-1) − F(i)| · i/t over the last t = memory (≤ window) differences, float32; newest weighs 1."""
        t = self.t if memory is None else min(memory, self.t)
        n = min(self._count, t)
        # Weights rolled to the ring's order: the slot just written (head-1) is the newest.
        w = np.zeros(self.t, dtype=np.float32)
        order = (self._head + np.arange(self.t)) % self.t  # oldest → newest
        if n:
            w[order[self.t - n:]] = shadow_weights(t, n)
        return (w @ self._diffs.reshape(self.t, -1)).reshape(self.size, self.size)

    def motion_levels(self, n: int) -> np.ndarray:
        """Mean per-pixel change of the newest n (≤ held) differences, newest first: how much the user moves now."""
        n = min(n, self._count)
        newest = (self._head - 1 - np.arange(n)) % self.t
        return self._diffs[newest].mean(axis=(1, 2))

    def image(self, memory: int | None = None) -> np.ndarray:
        """The current motion image (memory size t = memory, default the window), uint8 size×size."""
        return to_uint8(self.sum(memory))


def _deadband(old: float, new: float, band: float) -> float:
    """Hold old while new is within band of it; beyond, trail new at the band's edge."""
    if new > old + band:
        return new - band
    if new < old - band:
        return new + band
    return old


def _jumped(old: BodyBox, new: BodyBox) -> bool:
    return abs(new.x - old.x) + abs(new.y - old.y) > BOX_RESET_FRACTION * old.side

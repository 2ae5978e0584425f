"""Hand crop of paper 1 §3.1: project the hand joint, cut a 2L×2L window, segment, binarize, 50×50.

Scale. The paper writes L = K / d with K = 62 and d in millimetres, which would give windows of a
few hundredths of a pixel; d must be in metres. Then L = 62 / 2.0 = 31 px at 2 m, a 62 px window,
and in metric terms the half-window is S = K / f ≈ 62 / 580 ≈ 0.107 m at the Kinect v1 focal length:
a 21 cm square, just over a spread adult hand (palm 7–10 cm + fingers), as the paper's "smallest K
covering the whole hand" rule intends. K is tied to the Kinect's focal length, so the crop uses the
metric size instead: L = fx · S / d with each frame's own fx (`hand.crop_half_m`, or by default
S = hand.crop_k / 580 px, which gives the paper's windows exactly at f = 580 px). The same window
then covers the same 21 cm of hand on a D435 (f ≈ 425) or an Azure Kinect (f ≈ 504).

Segmentation. The hand is taken to be the nearest surface in the window: pixels within
[D_min, D_min + T] are foreground. T = 150 mm keeps a fist or a hand pointing at the sensor
(finger tips to wrist ≈ 15–19 cm, the tips being D_min) and drops the body and background behind.
A 0 depth means "no reading" (shadow, dropout, out of range) and is background, as is any padding
where the window leaves the image.

Occluders (ours, not in the paper). D_min over the whole window is fooled by anything nearer than
the hand inside it: a carried box, a table edge, the other hand, the head. The slab then holds the
occluder and the hand drops out: on the synthetic set 6.6 % of held-out crops, classified at 54–61 %,
near chance (`tools/hand_errors.py`, docs/results/hand.md). Two measures, both off at 0:
- `occluder_margin_mm`: readings more than this in front of the hand's own depth (the nearer of
  the reading at the hand pixel and the skeleton's z) are background. 200 mm: finger tips pointing
  at the sensor reach ~0.2 m in front of the hand joint, no further.
- `surface_step_mm`: the hand is the surface *connected* to the nearest reading next to the hand
  pixel (within a quarter of L), through neighbour steps of at most this depth (a flood fill); a
  disconnected nearer object is not a candidate for D_min. 100 mm: curled fingers in front of the
  palm step by up to ~10 cm between neighbouring pixels; an occluder's edge is a larger jump.

Canonical orientation (ours, `hand.orient = "forearm"`). The window is rotated about the hand pixel
so that the forearm (skeleton elbow → hand, projected in the image) points up. The network then no
longer has to learn every in-plane roll of the hand, which a model trained on one simulator's pose
sampler otherwise latches onto. The rotation is a nearest-neighbour warp of the raw depth (no depth
is interpolated across an edge), done before segmentation. When the elbow is unknown, or its
projection lies within 2 px of the hand's (a forearm pointing at the sensor has no image
direction), the window is not rotated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import cv2
import numpy as np

from teleopd.config import HandConfig

SIDE = 50  # CNN input side, paper 1 §3.3
PREPROCESSING = (
    "crop_k",
    "threshold_mm",
    "occluder_margin_mm",
    "surface_step_mm",
)  # the HandConfig fields that change a crop (numbers; hand.orient is checked beside them)
ORIENTS = ("none", "forearm")


@dataclass(frozen=True)
class HandCrop:
    """The CNN input, or why there is none; plus where it came from."""

    image: np.ndarray | None  # (50, 50) float32 in [0, 1], None when the state is unknown
    reason: str  # "" when image is set, else e.g. "no_depth", "too_far", "outside_image"
    box: tuple[int, int, int, int] | None  # x0, y0, x1, y1 (exclusive) in the depth image, may exceed it
    depth_m: float  # d used for L = fx·S / d (0 when unknown before it was measured)
    pixel: tuple[int, int] | None = None  # projected hand pixel (u, v)

    @property
    def ok(self) -> bool:
        """True when there is an image to classify."""
        return self.image is not None

    def mono8(self) -> np.ndarray | None:
        """The 50×50 crop as uint8 for debug publishing (HandCrop message)."""
        return None if self.image is None else (self.image * 255.0 + 0.5).astype(np.uint8)


KINECT_V1_FX = 580.0  # px: the focal length paper 1's K = 62 belongs to


def crop_half_m(cfg: HandConfig) -> float:
    """S of L = fx·S/d (metres): hand.crop_half_m, or hand.crop_k at Kinect v1's focal length."""
    return cfg.crop_half_m if cfg.crop_half_m > 0 else cfg.crop_k / KINECT_V1_FX


def window_k(cfg: HandConfig, fx: float) -> float:
    """fx·S (px·m): the K of L = K / d for a camera of focal length fx (= crop_k at f = 580 px)."""
    return fx * cfg.crop_half_m if cfg.crop_half_m > 0 else fx * cfg.crop_k / KINECT_V1_FX


def crop_settings(cfg: HandConfig) -> dict[str, float]:
    """The crop settings a model is trained with and must be run with (crop_k: the Kinect v1 K of S)."""
    out = {k: float(getattr(cfg, k)) for k in PREPROCESSING}
    if cfg.crop_half_m > 0:
        out["crop_k"] = cfg.crop_half_m * KINECT_V1_FX
    return out


def project(joint: Sequence[float], intrinsics: Mapping[str, float]) -> tuple[float, float] | None:
    """Pinhole projection of a camera-optical-frame point (x right, y down, z forward, metres)."""
    x, y, z = (float(c) for c in joint)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) or z <= 1e-6:
        return None
    return intrinsics["fx"] * x / z + intrinsics["cx"], intrinsics["fy"] * y / z + intrinsics["cy"]


def hand_depth_mm(depth: np.ndarray, u: int, v: int, radius: int) -> int:
    """Depth at the hand pixel; with no reading there, the nearest reading within `radius` (0: none)."""
    d = int(depth[v, u])
    if d:
        return d
    h, w = depth.shape
    patch = depth[max(0, v - radius): v + radius + 1, max(0, u - radius): u + radius + 1]
    valid = patch[patch > 0]
    # The nearest, not the median: the hand is the closest surface, and a missing reading at the
    # joint is usually an edge hole or shadow between the hand and what is behind it.
    return int(valid.min()) if valid.size else 0


def forearm_axis(hand_uv: tuple[float, float], elbow_uv: tuple[float, float] | None) -> tuple[float, float] | None:
    """Unit image vector elbow → hand, or None when it is unknown or shorter than 2 px."""
    if elbow_uv is None:
        return None
    du, dv = hand_uv[0] - elbow_uv[0], hand_uv[1] - elbow_uv[1]
    n = math.hypot(du, dv)
    if not (math.isfinite(n) and n >= 2.0):
        return None
    return du / n, dv / n


def cut_rotated(depth: np.ndarray, u: int, v: int, half: int, axis: tuple[float, float]) -> np.ndarray:
    """The 2·half window around (u, v), rotated so that `axis` points up (−v); zero outside the image."""
    big = int(math.ceil(half * math.sqrt(2.0))) + 1  # the rotated window's corners stay inside
    src = cut_window(depth, u - big, v - big, 2 * big)
    # Output (x, y) relative to its centre reads src at centre + x·e1 + y·e2: e2 (down) = −axis, e1 its
    # right-hand perpendicular, a proper rotation (no mirror).
    e2x, e2y = -axis[0], -axis[1]
    e1x, e1y = e2y, -e2x
    m = np.array([[e1x, e2x, big - half * (e1x + e2x)],
                  [e1y, e2y, big - half * (e1y + e2y)]], np.float64)
    return cv2.warpAffine(src, m, (2 * half, 2 * half), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def cut_window(depth: np.ndarray, x0: int, y0: int, size: int) -> np.ndarray:
    """depth[y0:y0+size, x0:x0+size], zero-padded where the window leaves the image."""
    h, w = depth.shape
    if x0 >= 0 and y0 >= 0 and x0 + size <= w and y0 + size <= h:
        return depth[y0: y0 + size, x0: x0 + size]
    out = np.zeros((size, size), dtype=depth.dtype)
    sx0, sy0 = max(0, x0), max(0, y0)
    sx1, sy1 = min(w, x0 + size), min(h, y0 + size)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - y0: sy1 - y0, sx0 - x0: sx1 - x0] = depth[sy0:sy1, sx0:sx1]
    return out


def hand_surface(w32: np.ndarray, near_limit_mm: float, seed_radius: int, step_mm: float) -> np.ndarray | None:
    """uint8 mask (1) of the readings that may be the hand: valid, not occluders, connected to the seed."""
    valid = (w32 > max(near_limit_mm, 0.0)).view(np.uint8)
    if not cv2.countNonZero(valid):
        return None
    if step_mm <= 0:
        return valid
    c = w32.shape[0] // 2  # the hand pixel
    r = min(seed_radius, c)
    near = slice(c - r, c + r + 1)
    _, _, seed, _ = cv2.minMaxLoc(w32[near, near], valid[near, near])  # nearest valid reading next to the hand pixel
    if seed[0] < 0:
        return valid  # nothing readable next to the hand pixel: the whole window
    # Invalid readings go in the mask first (floodFill does not cross nonzero mask pixels); the fill marks 2.
    mask = cv2.copyMakeBorder(valid ^ 1, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=1)
    cv2.floodFill(w32, mask, (c - r + seed[0], c - r + seed[1]), 0, step_mm, step_mm,
                  8 | cv2.FLOODFILL_MASK_ONLY | (2 << 8))
    return (mask[1:-1, 1:-1] == 2).view(np.uint8)


def represent(window: np.ndarray, threshold_mm: float, representation: str, near_limit_mm: float = 0.0,
              seed_radius: int = 0, step_mm: float = 0.0) -> np.ndarray | None:
    """Segment a uint16 window by D_min + T and return the 50×50 binarized or segmented image.

    D_min is taken over `hand_surface` (the whole valid window with the paper's settings, 0 / 0).
    """
    w32 = window.astype(np.float32)
    surface = hand_surface(w32, near_limit_mm, seed_radius, step_mm)
    if surface is None:
        return None
    d_min = cv2.minMaxLoc(w32, surface)[0]
    fg = w32 <= d_min + threshold_mm
    fg &= surface.view(bool)
    if representation == "binarized":
        img = fg.astype(np.float32)
    else:
        # Segmented: relative depth inside the slab, 1 at D_min down to 0.1 at D_min + T, 0 outside.
        # Relative, not raw millimetres, so the image does not depend on the user's distance.
        img = w32 * np.float32(-0.9 / threshold_mm) + np.float32(1.0 + 0.9 * d_min / threshold_mm)
        img *= fg
    interp = cv2.INTER_AREA if img.shape[0] > SIDE else cv2.INTER_LINEAR
    return cv2.resize(img, (SIDE, SIDE), interpolation=interp)


# A crop window wider than this many images, at the nearest depth a hand is read, is no hand crop: the
# focal length is absurd (a finite 1e308 would otherwise size the window, or overflow converting it).
MAX_WINDOW_IMAGES = 4


def crop_hand(
    depth: np.ndarray,
    intrinsics: Mapping[str, float],
    joint: Sequence[float] | None,
    cfg: HandConfig = HandConfig(),
    elbow: Sequence[float] | None = None,
) -> HandCrop:
    """The 50×50 CNN input for the hand at `joint`, or the reason its state is unknown.

    `elbow` (the same arm's elbow joint) orients the window when hand.orient is "forearm".
    """
    if joint is None:
        return HandCrop(None, "no_body", None, 0.0)
    uv = project(joint, intrinsics)
    if uv is None:
        return HandCrop(None, "behind_sensor", None, 0.0)
    h, w = depth.shape
    if not (math.isfinite(uv[0]) and math.isfinite(uv[1])):  # absurd finite inputs overflow to inf
        return HandCrop(None, "outside_image", None, 0.0)
    u, v = int(round(uv[0])), int(round(uv[1]))
    if not (0 <= u < w and 0 <= v < h):
        return HandCrop(None, "outside_image", None, 0.0, (u, v))
    k = window_k(cfg, float(intrinsics["fx"]))
    if not k <= MAX_WINDOW_IMAGES * max(w, h) * cfg.min_depth_m:  # an absurd focal length (NaN too)
        return HandCrop(None, "bad_intrinsics", None, 0.0, (u, v))
    # Search a quarter of the expected half-window for a reading when the hand pixel has none.
    radius = max(2, int(k / max(float(joint[2]), 0.3) / 4))
    d_mm = hand_depth_mm(depth, u, v, radius)
    if d_mm == 0:
        return HandCrop(None, "no_depth", None, 0.0, (u, v))
    d = d_mm / 1000.0
    if d < cfg.min_depth_m:
        return HandCrop(None, "too_near", None, d, (u, v))
    if d > cfg.max_depth_m:
        return HandCrop(None, "too_far", None, d, (u, v))
    half = max(2, int(round(k / d)))  # L = fx·S / d pixels
    x0, y0 = u - half, v - half
    box = (x0, y0, x0 + 2 * half, y0 + 2 * half)
    near_limit = min(d_mm, float(joint[2]) * 1000.0) - cfg.occluder_margin_mm if cfg.occluder_margin_mm > 0 else 0.0
    axis = forearm_axis(uv, project(elbow, intrinsics) if elbow is not None else None) \
        if cfg.orient == "forearm" else None
    window = cut_window(depth, x0, y0, 2 * half) if axis is None else cut_rotated(depth, u, v, half, axis)
    image = represent(window, cfg.threshold_mm, cfg.representation, near_limit,
                      radius, cfg.surface_step_mm)
    if image is None:
        return HandCrop(None, "empty_crop", box, d, (u, v))
    return HandCrop(image, "", box, d, (u, v))

"""Colour landmarks to the contract's 20 Kinect v1 joints in 3-D: depth patches, body-depth gating, mapping, ids.

The 33 landmarks are MediaPipe Pose's (BlazePose topology; left/right are the person's own, as in
the contract). The mapping to Kinect v1 joints:

| Kinect v1 joint | from landmarks |
|---|---|
| hip_center | midpoint of left_hip (23) and right_hip (24) |
| shoulder_center | midpoint of left_shoulder (11) and right_shoulder (12) |
| spine | hip_center + 0.34 · (shoulder_center − hip_center) (Kinect's spine joint sits a third up the torso) |
| head | midpoint of the ears (7, 8) |
| shoulder / elbow / wrist | shoulder (11/12), elbow (13/14), wrist (15/16) |
| hand | palm centre: mean of wrist (15/16), pinky knuckle (17/18) and index knuckle (19/20) |
| hip / knee / ankle | hip (23/24), knee (25/26), ankle (27/28) |
| foot | midpoint of heel (29/30) and foot index (31/32) |

Depth is read at a joint's pixel in the depth image registered to colour: a small patch, only
readings within the body's depth band (rejecting background seen past an edge and holes), and of
those the front surface. The surface point is pushed back along the viewing ray by the body
part's radius, since Kinect joints lie inside the body. A joint with no usable depth takes its
kinematic parent's depth and is marked inferred.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..messages import JOINT_NAMES

__all__ = ["Landmarks", "RegisteredDepth", "lift", "BodyIds", "JOINT_SOURCES", "INFERRED", "UNSEEN"]

# Confidence written for joints whose depth was inferred from the parent / that lie outside the image.
INFERRED = 0.3
UNSEEN = 0.0

# Kinect joint -> (landmark indices averaged in the image, radius pushed back along the ray in m,
# parent joint, largest depth step to the parent in m, longest bone to the parent in m). Listed
# parents first: the shoulders are the root, since at a desk the hips are often hidden by the table.
JOINT_SOURCES: dict[str, tuple[tuple[int, ...], float, str | None, float, float]] = {
    "shoulder_center": ((11, 12), 0.06, None, 0.0, 0.0),
    "head": ((7, 8), 0.08, "shoulder_center", 0.20, 0.40),
    "shoulder_left": ((11,), 0.05, "shoulder_center", 0.20, 0.30),
    "elbow_left": ((13,), 0.035, "shoulder_left", 0.40, 0.42),
    "wrist_left": ((15,), 0.025, "elbow_left", 0.40, 0.40),
    "hand_left": ((15, 17, 19), 0.02, "wrist_left", 0.15, 0.15),
    "shoulder_right": ((12,), 0.05, "shoulder_center", 0.20, 0.30),
    "elbow_right": ((14,), 0.035, "shoulder_right", 0.40, 0.42),
    "wrist_right": ((16,), 0.025, "elbow_right", 0.40, 0.40),
    "hand_right": ((16, 18, 20), 0.02, "wrist_right", 0.15, 0.15),
    "hip_center": ((23, 24), 0.08, "shoulder_center", 0.25, 0.70),
    "hip_left": ((23,), 0.07, "hip_center", 0.15, 0.25),
    "knee_left": ((25,), 0.05, "hip_left", 0.55, 0.60),
    "ankle_left": ((27,), 0.04, "knee_left", 0.55, 0.60),
    "foot_left": ((29, 31), 0.03, "ankle_left", 0.25, 0.30),
    "hip_right": ((24,), 0.07, "hip_center", 0.15, 0.25),
    "knee_right": ((26,), 0.05, "hip_right", 0.55, 0.60),
    "ankle_right": ((28,), 0.04, "knee_right", 0.55, 0.60),
    "foot_right": ((30, 32), 0.03, "ankle_right", 0.25, 0.30),
}
SPINE_FRACTION = 0.34
SHOULDERS = (11, 12)
TORSO = (11, 12, 23, 24)
BAND_NEAR_M = 1.0  # a hand may reach this far in front of the shoulders
BAND_FAR_M = 0.5  # nothing of the body lies farther behind the shoulders' surface than this
FRONT_M = 0.06  # readings within this of the nearest are the joint's surface (the rest: an edge's far side)


@dataclass(frozen=True)
class Landmarks:
    """One person's 2-D landmarks in colour pixels: xy (33, 2) and visibility (33,) in [0, 1]."""

    xy: np.ndarray
    visibility: np.ndarray


class RegisteredDepth:
    """Depth registered to the colour image by the SDK: patches read at colour pixels, points
    back-projected with the colour intrinsics and moved into the depth camera frame."""

    def __init__(self, depth_in_color: np.ndarray, color_intrinsics: dict[str, float], color_to_depth: np.ndarray):
        self.depth = depth_in_color
        self.shape = depth_in_color.shape
        self._k = tuple(color_intrinsics[k] for k in ("fx", "fy", "cx", "cy"))
        self._T = color_to_depth

    def patch(self, uv: np.ndarray, r: int) -> np.ndarray:
        """Valid readings (metres) of the (2r+1)² patch around a colour pixel."""
        h, w = self.shape
        iu, iv = int(round(uv[0])), int(round(uv[1]))
        p = self.depth[max(0, iv - r): min(h, iv + r + 1), max(0, iu - r): min(w, iu + r + 1)]
        return p[p > 0].astype(np.float64) * 1e-3

    def point(self, uv: np.ndarray, z: float) -> np.ndarray:
        """The point at depth z on a colour pixel's ray, in the depth camera frame."""
        fx, fy, cx, cy = self._k
        p = np.array([(uv[0] - cx) * z / fx, (uv[1] - cy) * z / fy, z])
        return self._T[:3, :3] @ p + self._T[:3, 3]


def _surface(z: np.ndarray, band: tuple[float, float]) -> float | None:
    """Front-surface depth of a patch's readings inside the body band, or None."""
    z = z[(z >= band[0]) & (z <= band[1])]
    if z.size == 0:
        return None
    front = z[z <= z.min() + FRONT_M]
    return float(np.median(front))


def _body_depth(lm: Landmarks, depth, r: int) -> float | None:
    """Median depth of the shoulders' patches (else the whole torso's): the reference of the body band."""
    for group in (SHOULDERS, TORSO):
        zs = [depth.patch(lm.xy[i], 2 * r) for i in group if lm.visibility[i] > 0.5]
        zs = [z for z in zs if z.size]
        if zs:
            return float(np.median(np.concatenate(zs)))
    return None


def lift(lm: Landmarks, depth) -> tuple[dict[str, list[float]], dict[str, float]] | None:
    """The 20 joints in the depth camera frame and a confidence per joint, or None without a torso depth.

    depth: a lookup in colour pixels (RegisteredDepth, or a device's own mapping): .shape of the
    colour image, .patch(uv, r) -> metres, .point(uv, z) -> depth-frame point.
    confidence: the landmark's visibility where its depth was measured, INFERRED (at most) where
    the depth came from the parent joint, UNSEEN where the landmark lies outside the image.
    """
    h, w = depth.shape
    r = max(2, round(w / 320))  # 2 px at 640 wide: a few cm at arm's length
    z_body = _body_depth(lm, depth, r)
    if z_body is None:
        return None
    band = (max(0.1, z_body - BAND_NEAR_M), z_body + BAND_FAR_M)
    pts: dict[str, np.ndarray] = {}
    surf_pts: dict[str, np.ndarray] = {}
    conf: dict[str, float] = {}
    surface: dict[str, float] = {}
    for name, (idx, radius, parent, max_dz, max_bone) in JOINT_SOURCES.items():
        uv = lm.xy[list(idx)].mean(axis=0)
        vis = float(lm.visibility[list(idx)].min())
        inside = 0 <= uv[0] < w and 0 <= uv[1] < h
        z = _surface(depth.patch(uv, r), band) if inside else None
        if z is None and inside:
            z = _surface(depth.patch(uv, 3 * r), band)
        if z is not None and parent is not None:
            # Depth that disagrees with the body (an occluder in front, background past an edge):
            # too far in depth from the parent joint, or a bone longer than a person's.
            if abs(z - surface[parent]) > max_dz or np.linalg.norm(depth.point(uv, z) - surf_pts[parent]) > max_bone:
                z = None
        if z is None:
            z = surface[parent] if parent else z_body
            vis = min(vis, INFERRED) if inside else UNSEEN
        surface[name] = z
        surf_pts[name] = depth.point(uv, z)
        pts[name] = depth.point(uv, z + radius)
        conf[name] = vis
    pts["spine"] = pts["hip_center"] + SPINE_FRACTION * (pts["shoulder_center"] - pts["hip_center"])
    conf["spine"] = min(conf["hip_center"], conf["shoulder_center"])
    joints = {n: [float(c) for c in pts[n]] for n in JOINT_NAMES}
    return joints, {n: round(float(np.clip(conf[n], 0.0, 1.0)), 3) for n in JOINT_NAMES}


class BodyIds:
    """Stable body ids: one id while a body stays tracked; a new one after it was lost for `max_gap`
    frames or its hip centre jumped farther than `max_jump_m` between frames (another person)."""

    def __init__(self, max_gap: int = 15, max_jump_m: float = 0.5):
        self._max_gap = max_gap
        self._max_jump = max_jump_m
        self._id = 0
        self._last: np.ndarray | None = None
        self._missing = 0

    def assign(self, hip_center: list[float] | None) -> int | None:
        """The id of this frame's body (None: no body this frame)."""
        if hip_center is None:
            self._missing += 1
            if self._missing > self._max_gap:
                self._last = None
            return None
        p = np.asarray(hip_center)
        if self._last is None or np.linalg.norm(p - self._last) > self._max_jump:
            self._id += 1
        self._last, self._missing = p, 0
        return self._id

"""A stick-figure sensor: hand-written frames of a person standing 2 m in front of a flat wall, no ray casting."""

from __future__ import annotations

import time

import numpy as np

from .. import messages

__all__ = ["INTRINSICS", "STANDING", "depth", "skeleton"]

INTRINSICS = {"fx": 580.0, "fy": 580.0, "cx": 319.5, "cy": 239.5}

# Camera optical frame (x right, y down, z forward); the user faces the sensor, so their right is -x.
STANDING = {
    "hip_center": (0.0, 0.10, 2.0), "spine": (0.0, -0.05, 2.0), "shoulder_center": (0.0, -0.40, 2.0),
    "head": (0.0, -0.60, 2.0),
    "shoulder_left": (0.18, -0.38, 2.0), "elbow_left": (0.22, -0.10, 2.0), "wrist_left": (0.23, 0.12, 2.0),
    "hand_left": (0.23, 0.20, 2.0),
    "shoulder_right": (-0.18, -0.38, 2.0), "elbow_right": (-0.22, -0.20, 1.80), "wrist_right": (-0.22, -0.15, 1.58),
    "hand_right": (-0.22, -0.14, 1.50),
    "hip_left": (0.10, 0.12, 2.0), "knee_left": (0.10, 0.55, 2.0), "ankle_left": (0.10, 0.95, 2.0),
    "foot_left": (0.10, 1.00, 1.92),
    "hip_right": (-0.10, 0.12, 2.0), "knee_right": (-0.10, 0.55, 2.0), "ankle_right": (-0.10, 0.95, 2.0),
    "foot_right": (-0.10, 1.00, 1.92),
}  # fmt: skip


def skeleton(seq: int, joints: dict | None = None, body_id: int = 1, sensor_id: str = "kinect0",
             stamp_ns: int | None = None) -> dict:
    """A SkeletonFrame message with one body (STANDING unless `joints` is given)."""
    return messages.skeleton_frame(sensor_id, seq, time.time_ns() if stamp_ns is None else stamp_ns,
                                   {body_id: joints or STANDING})


def depth(seq: int, sensor_id: str = "kinect0", stamp_ns: int | None = None, wall_mm: int = 3000) -> dict:
    """A DepthFrame message of a flat wall `wall_mm` away (the body is not drawn)."""
    img = np.full((480, 640), wall_mm, dtype=np.uint16)
    return messages.depth_frame(sensor_id, seq, time.time_ns() if stamp_ns is None else stamp_ns, img, INTRINSICS)

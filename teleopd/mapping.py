"""Invariant hand-to-robot mapping (paper 1 §3.2, eq. 1): a gripper goal from the user's skeleton.

Frames. Skeleton joints are in the camera optical frame (x right, y down, z forward); any right-handed
frame works because only differences of joints are used. The torso basis is

    v = (shoulder_center - spine)/|.|        the user's up
    h = (shoulder_left - shoulder_right)/|.| the user's left
    n = (h x v)/|.|                          the user's forward (out of the chest)

so for a user facing the camera n points at the camera. The controlling hand's vector from its
shoulder, divided by the arm length (upper arm + forearm), has coordinates (u1, u2, u3) in {n, h, v}
(ũ = u1 n + u2 h + u3 v; h and v need not be orthogonal). The goal in the robot base frame is

    P_G = (eta wX u1 + offset_x,  eta wY u2 + offset_y,  dZ + wZ u3),  eta = +1 direct, -1 mirror,

with the offsets 0 in the paper. The robot base frame follows REP-103: +X the robot's front (towards
its workspace), +Y its left, +Z up. So raising the hand always raises the gripper (no eta on Z).

- direct: the user's forward/left map to the robot's +X/+Y, as if standing in the robot's place,
  looking where it looks (behind it): the gripper moves in the same world direction as the hand.
- mirror: forward/left map to -X/-Y (a half turn about Z). For a user facing the robot across its
  workspace, the gripper again moves in the same world direction as the hand on all three axes:
  reach towards the robot and the gripper moves away from you, move left and it moves to your left.

Left hand: the mirrored construction, a reflection through the user's sagittal plane. It uses the left
shoulder/elbow/hand and the medial axis -h (towards the right shoulder) while n and v are kept, so a
left hand doing the mirror image of a right-hand motion gives the same P_G as that right-hand motion:
moving the left hand outwards (to the user's left) drives the goal like the right hand moving outwards
(to the user's right).
"""

from __future__ import annotations

import math

import numpy as np

from teleopd.config import MappingConfig

# Joints closer than this (metres) are treated as coincident: a basis built from them is noise.
MIN_SEGMENT_M = 1e-4
# |h x v| below this (the shoulders line up with the spine within ~0.06 deg) leaves no torso normal.
MIN_SINE = 1e-3

ARM_JOINTS = {
    "right": ("shoulder_right", "elbow_right", "hand_right"),
    "left": ("shoulder_left", "elbow_left", "hand_left"),
}
TORSO_JOINTS = ("spine", "shoulder_center", "shoulder_left", "shoulder_right")

Vec = tuple[float, float, float]


class DegenerateSkeleton(ValueError):
    """This frame's skeleton cannot define the mapping (NaN, missing or coincident joints)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def torso_basis(joints: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, h, v): the user's forward, left and up unit vectors (paper 1 §3.2)."""
    return tuple(np.array(x) for x in _torso_basis(joints))


def hand_coordinates(joints: dict[str, np.ndarray], side: str = "right") -> np.ndarray:
    """(u1, u2, u3): the arm-length-normalized hand vector in the torso basis (mirrored for the left)."""
    if side not in ARM_JOINTS:
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return np.array(_hand_coordinates(joints, side))


# The mapping runs on every frame before its JointCommand, on 3-vectors: as Python floats it costs a fraction of
# the numpy calls (each a few microseconds on a cold cache) and gives the same numbers (x . y summed left to
# right, as numpy does on three elements). Absurd inputs overflow to inf or NaN, which the checks below reject.


def _torso_basis(joints: dict[str, np.ndarray]) -> tuple[Vec, Vec, Vec]:
    sp, sc, ls, rs = (_joint(joints, name) for name in TORSO_JOINTS)
    v = _unit(_sub(sc, sp), "spine and shoulder_center coincide")
    h = _unit(_sub(ls, rs), "shoulder_left and shoulder_right coincide")
    normal = _cross(h, v)
    norm = math.sqrt(_dot(normal, normal))
    if not norm >= MIN_SINE:
        raise DegenerateSkeleton("shoulders are aligned with the spine: no torso plane")
    return (normal[0] / norm, normal[1] / norm, normal[2] / norm), h, v


def _hand_coordinates(joints: dict[str, np.ndarray], side: str) -> Vec:
    n, h, v = _torso_basis(joints)
    shoulder, elbow, hand = (_joint(joints, name) for name in ARM_JOINTS[side])
    arm = math.dist(elbow, shoulder) + math.dist(hand, elbow)
    if not arm >= MIN_SEGMENT_M:
        raise DegenerateSkeleton(f"{side} shoulder, elbow and hand coincide")
    d = _sub(hand, shoulder)
    u = (d[0] / arm, d[1] / arm, d[2] / arm)
    medial = h if side == "right" else (-h[0], -h[1], -h[2])
    # u = [n medial v] coords, by Cramer's rule: the basis is near orthonormal, and this costs ~5 us where
    # numpy.linalg.solve's per-call overhead is ~30 us on the command path.
    mv = _cross(medial, v)
    det = _dot(n, mv)
    if det == 0.0:  # (numpy gave inf or NaN here, rejected below)
        raise DegenerateSkeleton("joint coordinates are too large")
    coords = (_dot(u, mv) / det, _dot(n, _cross(u, v)) / det, _dot(n, _cross(medial, u)) / det)
    if not all(map(math.isfinite, coords)):
        raise DegenerateSkeleton("joint coordinates are too large")  # overflow of absurd inputs
    return coords


def hand_goal(
    joints: dict[str, np.ndarray], cfg: MappingConfig, side: str = "right", mode: str | None = None
) -> np.ndarray:
    """P_G (3,) in the robot base frame for this skeleton (eq. 1); `mode` overrides cfg.mode."""
    if side not in ARM_JOINTS:
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    u1, u2, u3 = _hand_coordinates(joints, side)
    mode = mode or cfg.mode
    if mode not in ("direct", "mirror"):
        raise ValueError(f"mode must be 'direct' or 'mirror', got {mode!r}")
    eta = 1.0 if mode == "direct" else -1.0
    return np.array(
        [eta * cfg.omega_x * u1 + cfg.offset_x, eta * cfg.omega_y * u2 + cfg.offset_y, cfg.delta_z + cfg.omega_z * u3]
    )


def _joint(joints: dict[str, np.ndarray], name: str) -> Vec:
    try:
        x = joints[name]
    except KeyError:
        raise DegenerateSkeleton(f"joint {name} is missing") from None
    if type(x) is not np.ndarray or x.dtype != np.float64:  # (the stages pass float64 arrays)
        x = np.asarray(x, dtype=float)
    if x.shape != (3,):
        raise DegenerateSkeleton(f"joint {name} is not a finite 3-vector")
    a, b, c = x.tolist()
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise DegenerateSkeleton(f"joint {name} is not a finite 3-vector")
    return a, b, c


def _sub(a: Vec, b: Vec) -> Vec:
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec, b: Vec) -> Vec:
    """a × b of two 3-vectors (numpy.cross's formula)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def _unit(x: Vec, reason: str) -> Vec:
    norm = math.sqrt(_dot(x, x))
    if norm < MIN_SEGMENT_M:
        raise DegenerateSkeleton(reason)
    if not math.isfinite(norm):
        raise DegenerateSkeleton("joint coordinates are too large")
    return x[0] / norm, x[1] / norm, x[2] / norm

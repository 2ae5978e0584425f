"""A second hand model, built apart from hand.py: every part an ellipsoid, its own finger kinematics.

hand.py draws a box palm and capsule phalanges bent by fixed ratios of one curl. This model draws
a domed palm and a thenar pad as ellipsoids, each phalanx as an ellipsoid flattened front to back,
knuckles on an arc, and bends fingers with the coupling of real hands (DIP ≈ 2/3 PIP, MCP leading
at small curls) with the spread closing as the finger flexes. The thumb is a chain of three
ellipsoids driven by abduction, opposition and flexion angles rather than by fixed key points.
Same hand-local axes (a, t, d) and the same `hand_center`, so the skeleton and the open/closed
labels of a HandPose mean the same thing for both models.
"""

from __future__ import annotations

import math

import numpy as np

from .hand import HandDims, HandPlacement, HandPose
from .raycast import Primitives
from .vec import cross, norm

__all__ = ["ellipsoid_hand", "finger_chain", "thumb_chain"]

_LEN = np.array([0.9, 1.0, 0.94, 0.76])  # finger lengths × the middle finger
_SEG = np.array([0.46, 0.30, 0.24])  # proximal, middle, distal share of a finger
_ARC_T = np.array([0.38, 0.13, -0.12, -0.36])  # knuckle positions across the palm width
_A, _T, _D = np.eye(3)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix."""
    k = axis / norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def _frame(direction: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Columns: the long axis, a side axis orthogonal to it, and their cross product."""
    x = direction / norm(direction)
    y = side - (side @ x) * x
    y = y / norm(y)
    return np.stack([x, y, cross(x, y)], axis=1)


def finger_chain(dims: HandDims, pose: HandPose, i: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Joint positions and segment frames of finger i (local): [(start, end)] per phalanx."""
    c = float(pose.curl[i])
    mcp = math.radians(92.0) * c ** 0.8
    pip = math.radians(108.0) * c
    dip = pip * 2.0 / 3.0
    spread = float(pose.spread[i]) * (1.0 - 0.6 * c)
    pl, pw = dims.palm_length, dims.palm_width
    t = _ARC_T[i]
    base = np.array([pl * (1.0 - 0.35 * t * t) - (0.05 * pl if i == 3 else 0.0), t * pw, 0.0])
    Rs = _rot(_D, spread)
    full = _LEN[i] * (1.0 - dims.palm_ratio) * dims.length  # knuckle to tip
    out, p, flex = [], base, 0.0
    for k, bend in enumerate((mcp, pip, dip)):
        flex += bend
        direction = Rs @ np.array([math.cos(flex), 0.0, -math.sin(flex)])
        q = p + full * _SEG[k] * direction
        out.append((p, q))
        p = q
    return out


def thumb_chain(dims: HandDims, pose: HandPose) -> list[tuple[np.ndarray, np.ndarray]]:
    """Metacarpal, proximal and distal thumb segments (local) from abduction, opposition, flexion."""
    if pose.thumb == "fist":
        abd, opp, flex = 0.5, 1.0, 0.95
    elif pose.thumb == "straight":
        abd, opp, flex = 0.1 + 0.5 * pose.thumb_abduction, 0.35, 0.05
    else:
        abd, opp, flex = pose.thumb_abduction, 0.15, 0.1
        if pose.thumb == "blend":
            w = pose.thumb_blend
            abd, opp, flex = (1 - w) * abd + w * 0.5, (1 - w) * opp + w * 1.0, (1 - w) * flex + w * 0.95
    L, pw = dims.length, dims.palm_width
    cmc = np.array([0.12 * dims.palm_length, 0.3 * pw, -0.2 * dims.thickness])
    d1 = math.cos(abd) * _A + math.sin(abd) * _T - (0.25 + 0.6 * opp) * _D
    d1 = d1 / norm(d1)
    toward = -_T - 0.6 * _D + 0.3 * _A  # across the palm, over the curled fingers
    axis = cross(d1, toward)
    if norm(axis) < 1e-6:
        axis = _D
    out, p, d = [], cmc, d1
    for k, (length, bend) in enumerate(((0.25 * L, 0.0), (0.16 * L, 0.9 * flex), (0.12 * L, 0.8 * flex))):
        d = _rot(axis, bend) @ d
        q = p + length * d
        out.append((p, q))
        p = q
    return out


def ellipsoid_hand(dims: HandDims, pose: HandPose, place: HandPlacement, label: int) -> Primitives:
    """The hand's solids (ellipsoids only) in the parent frame of `place`."""
    A, w = place.axes(), place.wrist
    fr = dims.finger_radius
    pl, pw, th = dims.palm_length, dims.palm_width, dims.thickness
    parts = [
        (np.array([0.52 * pl, 0.0, 0.0]), np.eye(3), np.array([0.56 * pl, 0.52 * pw, 0.5 * th])),  # palm dome
        (np.array([0.3 * pl, 0.28 * pw, -0.28 * th]), np.eye(3), np.array([0.28 * pl, 0.22 * pw, 0.4 * th])),  # thenar
        (np.array([0.04 * pl, 0.0, 0.0]), np.eye(3), np.array([0.12 * pl, 0.42 * pw, 0.42 * th])),  # wrist root
    ]
    for i in range(4):
        for k, (p, q) in enumerate(finger_chain(dims, pose, i)):
            r = fr * (1.02 - 0.1 * k) * (0.88 if i == 3 else 1.0)
            half = 0.5 * norm(q - p) + 0.6 * r  # overlap at the joints
            parts.append((0.5 * (p + q), _frame(q - p, _T), np.array([half, r, 0.85 * r])))
    for k, (p, q) in enumerate(thumb_chain(dims, pose)):
        r = fr * (1.5, 1.15, 1.0)[k]
        parts.append((0.5 * (p + q), _frame(q - p, _D), np.array([0.5 * norm(q - p) + 0.5 * r, r, 0.9 * r])))
    c = float(np.mean(pose.curl))
    if c > 0.55:  # the flesh inside a closing fist
        g = min((c - 0.55) / 0.4, 1.0)
        prox = _SEG[0] * (1.0 - dims.palm_ratio) * dims.length
        parts.append((np.array([pl + 0.1 * prox, 0.0, -0.5 * th - 0.35 * g * prox]), np.eye(3),
                      np.array([0.45 * prox, 0.48 * pw, 0.2 * th + 0.3 * g * prox])))
    out = Primitives()
    out.ellipsoids = [(w + A @ ctr, A @ Q, s, label) for ctr, Q, s in parts]
    return out

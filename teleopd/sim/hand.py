"""Articulated hand: a palm box plus five fingers of capsule phalanges with per-joint flexion.

Hand-local coordinates (metres) are along (a, t, d): a = finger direction (wrist to knuckles),
t = thumb side, d = dorsal (back of the hand); the palm normal is n = -d. For a right hand
t = a × n, for a left hand t = n × a, so one local geometry serves both sides.

Poses (`HandPose.kind`) and their open/closed label:
  open            fingers extended (curl 0–0.15), varying spread, thumb abducted   -> open
  fist            fingers curled (curl 0.9–1.05), thumb across the middle phalanges -> closed
  thumb_straight  fist with the thumb extended (paper 1, Fig. 5)                  -> closed
  half            curl 0.25–0.4 or 0.6–0.8 (the band 0.4–0.6 is never sampled);
                  label rule: closed iff mean finger curl >= 0.5                   -> open/closed
  point           index extended, others curled (gestures only)                   -> unknown
Curl c maps to flexion MCP = 85°·c, PIP = 105°·c, DIP = 80°·c. A curled hand also gets a soft-tissue
filler inside the finger loop (a real fist is a solid blob, not a ring of bones).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .raycast import Primitives
from .vec import cross, norm

HAND_POSES = ("open", "fist", "thumb_straight", "half", "point")
CURL_BAND = (0.4, 0.6)  # half-closed curls inside this band are ambiguous and never sampled

_MCP, _PIP, _DIP = np.radians(85.0), np.radians(105.0), np.radians(80.0)
_FINGER_T = np.array([0.375, 0.125, -0.125, -0.375])  # knuckle offsets across the palm, × palm width
_FINGER_LEN = np.array([0.92, 1.0, 0.95, 0.78])  # × middle finger length
_PHALANX = np.array([0.5, 0.3, 0.2])  # proximal, middle, distal fractions of a finger


HAND_MODELS = ("capsule", "ellipsoid")  # this module's model, and hand_ellipsoid.py's


@dataclass(frozen=True)
class HandDims:
    """Hand size, proportions and covering of one subject (metres), and which hand model draws it."""

    palm_width: float = 0.085  # across the knuckles (7–10 cm adults, 5–7 cm children)
    length: float = 0.19  # wrist crease to the middle finger tip
    palm_ratio: float = 0.47  # palm length / hand length
    finger_scale: float = 1.0  # finger thickness factor
    glove_m: float = 0.0  # glove thickness added to fingers and palm (0 = bare)
    model: str = "capsule"  # HAND_MODELS

    @property
    def palm_length(self) -> float:
        return self.palm_ratio * self.length

    @property
    def finger_radius(self) -> float:
        return 0.105 * self.palm_width * self.finger_scale + self.glove_m

    @property
    def thickness(self) -> float:
        return 0.3 * self.palm_width + 2 * self.glove_m


@dataclass(frozen=True)
class HandPose:
    """Finger curls (index, middle, ring, little), spreads (rad) and the thumb configuration."""

    kind: str = "open"
    curl: tuple[float, float, float, float] = (0.05, 0.05, 0.05, 0.05)
    spread: tuple[float, float, float, float] = (0.15, 0.03, -0.1, -0.2)
    thumb: str = "open"  # open | fist | straight | blend
    thumb_abduction: float = 0.8  # rad, in the palm plane away from the index (open / straight)
    thumb_blend: float = 0.0  # 0 = open thumb, 1 = fist thumb (thumb == "blend")

    @property
    def label(self) -> str:
        """open / closed / unknown, by the rule in the module docstring."""
        if self.kind == "point":
            return "unknown"
        if self.kind in ("fist", "thumb_straight"):
            return "closed"
        if self.kind == "open":
            return "open"
        return "closed" if float(np.mean(self.curl)) >= 0.5 else "open"

    @staticmethod
    def sample(rng: np.random.Generator, kind: str, closed: bool | None = None) -> "HandPose":
        """A random pose of the given kind (for 'half': closed picks the side of the band)."""
        spread_open = rng.uniform(0.0, 0.32) * np.array([1.0, 0.15, -0.6, -1.2]) + rng.normal(0, 0.03, 4)
        if kind == "open":
            return HandPose(kind, tuple(rng.uniform(0.0, 0.15, 4)), tuple(spread_open), "open",
                            float(rng.uniform(0.45, 1.05)))
        if kind == "fist":
            return HandPose(kind, tuple(rng.uniform(0.9, 1.05, 4)), tuple(rng.normal(0, 0.03, 4)), "fist")
        if kind == "thumb_straight":
            return HandPose(kind, tuple(rng.uniform(0.88, 1.05, 4)), tuple(rng.normal(0, 0.03, 4)), "straight",
                            float(rng.uniform(0.0, 0.8)))
        if kind == "half":
            if closed is None:
                closed = bool(rng.random() < 0.5)
            lo, hi = (CURL_BAND[1], 0.8) if closed else (0.25, CURL_BAND[0])
            c = rng.uniform(lo, hi)
            curl = np.clip(c + rng.normal(0, 0.03, 4), lo, hi)
            return HandPose(kind, tuple(curl), tuple(spread_open * (1 - c)), "blend", float(rng.uniform(0.5, 1.0)),
                            float(c))
        if kind == "point":
            curl = (float(rng.uniform(0.0, 0.1)), *rng.uniform(0.9, 1.05, 3))
            return HandPose(kind, tuple(curl), (0.05, 0.0, 0.0, 0.0), "fist")
        raise ValueError(f"unknown hand pose kind {kind!r} (known: {', '.join(HAND_POSES)})")

    @staticmethod
    def blend(p: "HandPose", q: "HandPose", w: float) -> "HandPose":
        """Intermediate pose (w = 0: p, 1: q), e.g. while opening or closing; kind 'half' in between."""
        if w <= 0:
            return p
        if w >= 1:
            return q
        curl = tuple((1 - w) * np.asarray(p.curl) + w * np.asarray(q.curl))
        spread = tuple((1 - w) * np.asarray(p.spread) + w * np.asarray(q.spread))
        tb = (1 - w) * _thumb_closure(p) + w * _thumb_closure(q)
        return HandPose("half", curl, spread, "blend", (1 - w) * p.thumb_abduction + w * q.thumb_abduction, float(tb))


def _thumb_closure(p: HandPose) -> float:
    return {"open": 0.0, "straight": 0.2, "fist": 1.0}.get(p.thumb, p.thumb_blend)


def _thumb_points(dims: HandDims, pose: HandPose) -> np.ndarray:
    """CMC, MCP, IP, tip of the thumb in hand-local (a, t, d) coordinates."""
    pl, pw, L = dims.palm_length, dims.palm_width, dims.length
    lm, lp, ld = 0.24 * L, 0.17 * L, 0.13 * L
    cmc = np.array([0.15 * pl, 0.30 * pw, -0.25 * dims.thickness])

    def extended(abd: float, palmar: float) -> np.ndarray:
        u1 = np.array([np.cos(abd), np.sin(abd), -palmar])
        u1 /= norm(u1)
        u2 = np.array([np.cos(abd * 0.7), np.sin(abd * 0.7), -palmar * 0.5])
        u2 /= norm(u2)
        mcp = cmc + lm * u1
        ip = mcp + lp * u2
        return np.stack([cmc, mcp, ip, ip + ld * u2])

    fr = dims.finger_radius
    fist = np.stack([
        cmc,
        np.array([0.50 * pl, 0.42 * pw, -0.55 * lp - fr]),
        np.array([0.80 * pl, 0.12 * pw, -1.05 * lp - fr]),
        np.array([0.90 * pl, -0.18 * pw, -1.1 * lp - fr]),
    ])
    if pose.thumb == "fist":
        return fist
    if pose.thumb == "straight":
        # Adducted or mildly abducted along the side of the curled index, out of the palm plane.
        return extended(0.15 + 0.5 * pose.thumb_abduction, 0.35)
    open_ = extended(pose.thumb_abduction, 0.25)
    if pose.thumb == "open":
        return open_
    w = pose.thumb_blend
    return (1 - w) * open_ + w * fist


def hand_local(dims: HandDims, pose: HandPose):
    """Local solids: list of capsules (p, q, r) and the palm box (centre, half-extents)."""
    pl, pw, fr = dims.palm_length, dims.palm_width, dims.finger_radius
    mid_len = 0.53 * dims.length
    caps = []
    for i in range(4):
        base = np.array([pl - (0.08 * pl if i == 3 else 0.0), _FINGER_T[i] * pw, 0.0])
        sp, c = pose.spread[i], pose.curl[i]
        flex = np.cumsum([_MCP * c, _PIP * c, _DIP * c])
        p = base
        for k in range(3):
            seg = _FINGER_LEN[i] * mid_len * _PHALANX[k]
            th = flex[k]
            direction = np.array([np.cos(th) * np.cos(sp), np.cos(th) * np.sin(sp), -np.sin(th)])
            q = p + seg * direction
            caps.append((p, q, fr * (1.0 - 0.08 * k) * (0.9 if i == 3 else 1.0)))
            p = q
    th = _thumb_points(dims, pose)
    for k, r in enumerate((1.45 * fr, 1.1 * fr, 1.0 * fr)):
        caps.append((th[k], th[k + 1], r))
    palm = (np.array([0.5 * pl, 0.0, 0.0]), np.array([0.5 * pl, 0.5 * pw - 0.3 * fr, 0.5 * dims.thickness]))
    return caps, palm


def fist_filler(dims: HandDims, pose: HandPose):
    """Soft tissue filling the loop of the curled fingers: (centre, semi-axes) in hand-local
    coordinates, or None for open hands. Grows with the curl of the four fingers."""
    c = float(np.mean(pose.curl))
    if c < 0.55:
        return None
    g = min((c - 0.55) / 0.4, 1.0)
    prox = _PHALANX[0] * 0.53 * dims.length
    depth = g * 0.5 * prox  # along -d, from the palm surface into the loop
    centre = np.array([dims.palm_length - 0.35 * prox, 0.0, -0.5 * dims.thickness - 0.5 * depth])
    return centre, np.array([0.4 * prox, 0.45 * dims.palm_width, max(0.5 * depth + 0.004, 0.004)])


@dataclass(frozen=True)
class HandPlacement:
    """Where a hand is: wrist position and the unit finger direction a and palm normal n (one frame)."""

    wrist: np.ndarray
    fingers: np.ndarray
    palm: np.ndarray
    side: str = "right"

    def axes(self) -> np.ndarray:
        """3×3 matrix with columns a, t, d (hand-local axes in the parent frame)."""
        a, n = self.fingers, self.palm
        t = cross(a, n) if self.side == "right" else cross(n, a)
        return np.stack([a, t, -n], axis=1)


def hand_primitives(dims: HandDims, pose: HandPose, place: HandPlacement, label: int) -> Primitives:
    """The hand's solids in the parent frame of `place`, drawn by the model dims.model names."""
    if dims.model == "ellipsoid":
        from .hand_ellipsoid import ellipsoid_hand

        return ellipsoid_hand(dims, pose, place, label)
    if dims.model != "capsule":
        raise ValueError(f"unknown hand model {dims.model!r} (known: {', '.join(HAND_MODELS)})")
    A = place.axes()
    w = place.wrist
    caps, (pc, ph) = hand_local(dims, pose)
    out = Primitives()
    out.capsules = [(w + A @ p, w + A @ q, float(r), label) for p, q, r in caps]
    out.boxes = [(w + A @ pc, A, ph, label)]
    filler = fist_filler(dims, pose)
    if filler is not None:
        out.ellipsoids = [(w + A @ filler[0], A, filler[1], label)]
    return out


def hand_center(dims: HandDims, place: HandPlacement) -> np.ndarray:
    """The true 'hand' joint: the palm centre (Kinect v1's hand joint lies on the hand blob)."""
    return place.wrist + 0.55 * dims.palm_length * place.fingers

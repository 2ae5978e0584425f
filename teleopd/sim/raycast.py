"""Analytic ray casting of capsules, ellipsoids, boxes and planes into a z-buffer with part labels.

Every primitive is given in the sensor's optical frame. A pixel's ray is (X, Y, 1) t, so the ray
parameter t of a hit is its depth z directly. Each primitive is intersected only over the pixel
box of its projected bounding box, so cost scales with the image area it covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .sensor import Sensor

# Part labels in the label image (uint8).
NONE, FLOOR, WALL, CLUTTER = 0, 1, 2, 3
PERSON_BASE = 16  # person p: PERSON_BASE + 4p + {0 body, 1 right hand, 2 left hand}
BODY, RIGHT_HAND, LEFT_HAND = 0, 1, 2


_BATCH_ELEMENTS = 40000  # largest (pixels × capsules) evaluated as one batch
_BATCH_MAX_AREA = 2500  # only capsules covering at most this many pixels are batched


def _area(box) -> int:
    return (box[2] - box[0]) * (box[3] - box[1])


def person_label(person: int, part: int) -> int:
    """Label code of a part of person `person` (0-based)."""
    return PERSON_BASE + 4 * person + part


@dataclass
class Primitives:
    """Solids of one scene, all in the optical frame; labels are uint8 part codes."""

    capsules: list[tuple[np.ndarray, np.ndarray, float, int]] = field(default_factory=list)  # a, b, radius, label
    ellipsoids: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = field(
        default_factory=list
    )  # centre, R, semi-axes, label
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = field(
        default_factory=list
    )  # centre, R, half-extents, label
    planes: list[tuple[np.ndarray, float, int]] = field(default_factory=list)  # n, d (n·p = d), label

    def extend(self, other: "Primitives") -> None:
        self.capsules += other.capsules
        self.ellipsoids += other.ellipsoids
        self.boxes += other.boxes
        self.planes += other.planes

    def transformed(self, R: np.ndarray, t: np.ndarray) -> "Primitives":
        """The same solids under p -> R p + t."""
        out = Primitives()
        out.capsules = [(R @ a + t, R @ b + t, r, lab) for a, b, r, lab in self.capsules]
        out.ellipsoids = [(R @ c + t, R @ Q, s, lab) for c, Q, s, lab in self.ellipsoids]
        out.boxes = [(R @ c + t, R @ Q, h, lab) for c, Q, h, lab in self.boxes]
        out.planes = [(R @ n, d + float((R @ n) @ t), lab) for n, d, lab in self.planes]
        return out


def _pixel_box(lo: np.ndarray, hi: np.ndarray, s: Sensor, roi: tuple[int, int, int, int]):
    """Pixel box (u0, v0, u1, v1) covering the projection of the 3D box [lo, hi], clipped to roi."""
    ru0, rv0, ru1, rv1 = roi
    if hi[2] <= 1e-3:
        return None  # entirely behind the camera
    if lo[2] <= 0.05:
        return roi  # straddles the camera plane: be conservative
    zs = (lo[2], hi[2])
    us = [s.fx * x / z + s.cx for x in (lo[0], hi[0]) for z in zs]
    vs = [s.fy * y / z + s.cy for y in (lo[1], hi[1]) for z in zs]
    u0 = max(ru0, int(math.floor(min(us))))
    u1 = min(ru1, int(math.ceil(max(us))) + 1)
    v0 = max(rv0, int(math.floor(min(vs))))
    v1 = min(rv1, int(math.ceil(max(vs))) + 1)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1


def _commit(t: np.ndarray, zsub: np.ndarray, lsub: np.ndarray, label: int) -> None:
    closer = t < zsub
    np.copyto(zsub, t, where=closer)
    np.copyto(lsub, np.uint8(label), where=closer)


def render(prims: Primitives, sensor: Sensor, roi: tuple[int, int, int, int] | None = None,
           z: np.ndarray | None = None, labels: np.ndarray | None = None):
    """Ideal depth (metres, float32, inf = nothing) and part labels over roi = (u0, v0, u1, v1).

    Pass `z`/`labels` (e.g. a cached render of the static background) to draw on top of them.
    """
    roi = roi or (0, 0, sensor.width, sensor.height)
    ru0, rv0, ru1, rv1 = roi
    H, W = rv1 - rv0, ru1 - ru0
    if z is None:
        z = np.full((H, W), np.inf, dtype=np.float32)
        labels = np.zeros((H, W), dtype=np.uint8)
    Xf, Yf, R2f = sensor.rays()
    inf = np.float32(np.inf)
    # Solids are assumed to lie in front of the camera (z > 0), so hits behind it are not masked.
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for n, d, lab in prims.planes:
            X, Y = Xf[rv0:rv1, ru0:ru1], Yf[rv0:rv1, ru0:ru1]
            if d < 0:  # orient so the camera is on the negative side: hits have n·ray > 0
                n, d = -n, -d
            den = np.float32(n[0]) * X + np.float32(n[1]) * Y + np.float32(n[2])
            # Rays parallel to or leaving the plane get a huge t instead of a mask (cheaper).
            t = np.float32(d) / np.maximum(den, np.float32(1e-30))
            _commit(t, z, labels, lab)

        for c, Q, s, lab in prims.ellipsoids:
            ext = np.sqrt(((Q * s) ** 2).sum(1))
            box = _pixel_box(c - ext, c + ext, sensor, roi)
            if box is None:
                continue
            u0, v0, u1, v1 = box
            X, Y = Xf[v0:v1, u0:u1], Yf[v0:v1, u0:u1]
            M = (Q.T / s[:, None]).astype(np.float32)  # ellipsoid space: p' = M (p - c)
            o = -(M @ c)
            d0 = M[0, 0] * X + M[0, 1] * Y + M[0, 2]
            d1 = M[1, 0] * X + M[1, 1] * Y + M[1, 2]
            d2 = M[2, 0] * X + M[2, 1] * Y + M[2, 2]
            a = d0 * d0 + d1 * d1 + d2 * d2
            b = np.float32(o[0]) * d0 + np.float32(o[1]) * d1 + np.float32(o[2]) * d2
            h = b * b - a * np.float32(o @ o - 1.0)
            t = (-b - np.sqrt(h)) / a  # NaN where missed: NaN never wins the depth test
            _commit(t, z[v0 - rv0:v1 - rv0, u0 - ru0:u1 - ru0], labels[v0 - rv0:v1 - rv0, u0 - ru0:u1 - ru0], lab)

        for c, Q, hx, lab in prims.boxes:
            ext = (np.abs(Q) * hx).sum(1)
            box = _pixel_box(c - ext, c + ext, sensor, roi)
            if box is None:
                continue
            u0, v0, u1, v1 = box
            X, Y = Xf[v0:v1, u0:u1], Yf[v0:v1, u0:u1]
            M = Q.T.astype(np.float32)
            o = -(M @ c)
            tnear = np.full(X.shape, -np.inf, dtype=np.float32)
            tfar = np.full(X.shape, np.inf, dtype=np.float32)
            for i in range(3):
                di = M[i, 0] * X + M[i, 1] * Y + M[i, 2]
                inv = np.float32(1.0) / di
                t1 = (np.float32(-hx[i] - o[i])) * inv
                t2 = (np.float32(hx[i] - o[i])) * inv
                np.maximum(tnear, np.minimum(t1, t2), out=tnear)
                np.minimum(tfar, np.maximum(t1, t2), out=tfar)
            np.copyto(tnear, inf, where=~(tnear <= tfar))
            _commit(tnear, z[v0 - rv0:v1 - rv0, u0 - ru0:u1 - ru0], labels[v0 - rv0:v1 - rv0, u0 - ru0:u1 - ru0], lab)

        # Capsules: small ones of one label (a hand's phalanges) are batched over their common
        # pixel box, which saves the per-call overhead that dominates for tiny solids.
        caps = prims.capsules
        boxes = [_pixel_box(np.minimum(pa, pb) - r, np.maximum(pa, pb) + r, sensor, roi) for pa, pb, r, _ in caps]
        i = 0
        while i < len(caps):
            box = boxes[i]
            if box is None:
                i += 1
                continue
            lab = caps[i][3]
            j, ub = i + 1, list(box)
            while j < len(caps) and caps[j][3] == lab and boxes[j] is not None and _area(box) <= _BATCH_MAX_AREA:
                nb = boxes[j]
                if _area(nb) > _BATCH_MAX_AREA:
                    break
                cand = [min(ub[0], nb[0]), min(ub[1], nb[1]), max(ub[2], nb[2]), max(ub[3], nb[3])]
                if (cand[2] - cand[0]) * (cand[3] - cand[1]) * (j - i + 1) > _BATCH_ELEMENTS:
                    break
                ub = cand
                j += 1
            u0, v0, u1, v1 = ub if j > i + 1 else box
            X, Y, R2 = Xf[v0:v1, u0:u1], Yf[v0:v1, u0:u1], R2f[v0:v1, u0:u1]
            if j > i + 1:
                group = [c for c, b in zip(caps[i:j], boxes[i:j]) if b is not None]
                pa = np.array([c[0] for c in group])
                pb = np.array([c[1] for c in group])
                r = np.array([c[2] for c in group])
                t = np.fmin.reduce(_capsule(X, Y, R2, pa, pb, r), axis=0)
            else:
                t = _capsule(X, Y, R2, caps[i][0], caps[i][1], caps[i][2])
            _commit(t, z[v0 - rv0:v1 - rv0, u0 - ru0:u1 - ru0], labels[v0 - rv0:v1 - rv0, u0 - ru0:u1 - ru0], lab)
            i = j
    return z, labels


def _capsule(X, Y, R2, pa, pb, r):
    """Ray parameter of the first hit of rays (X, Y, 1) from the origin with capsule [pa, pb], r
    (NaN: miss). pa, pb (3,) and r scalar, or (k, 3) and (k,) for k capsules -> (k, h, w)."""
    f = np.float32
    pa = np.asarray(pa, dtype=np.float32)
    pb = np.asarray(pb, dtype=np.float32)
    r = np.asarray(r, dtype=np.float32)
    if pa.ndim == 2:  # batch: per-capsule scalars become (k, 1, 1)
        pa, pb, r = pa[:, :, None, None], pb[:, :, None, None], r[:, None, None]
        X, Y, R2 = X[None], Y[None], R2[None]
    ba = pb - pa
    baba = (ba * ba).sum(0 if pa.ndim == 1 else 1)
    baoa = -(ba * pa).sum(0 if pa.ndim == 1 else 1)
    oaoa = (pa * pa).sum(0 if pa.ndim == 1 else 1)
    obob = (pb * pb).sum(0 if pa.ndim == 1 else 1)
    ax = (lambda v, k: v[k]) if pa.ndim == 1 else (lambda v, k: v[:, k])
    bard = ax(ba, 0) * X + ax(ba, 1) * Y + ax(ba, 2)
    rdoa = -(ax(pa, 0) * X + ax(pa, 1) * Y + ax(pa, 2))
    A = baba * R2 - bard * bard
    B = baba * rdoa - baoa * bard
    C = baba * oaoa - baoa * baoa - r * r * baba
    h = B * B - A * C
    t = (-B - np.sqrt(h)) / A
    y = baoa + t * bard
    side = (h >= 0) & (y > 0) & (y < baba)
    # Caps: the sphere at whichever end the infinite-cylinder hit fell beyond.
    at_a = y <= 0
    rdoc = np.where(at_a, rdoa, -(ax(pb, 0) * X + ax(pb, 1) * Y + ax(pb, 2)))
    ococ = np.where(at_a, oaoa, obob)
    h2 = rdoc * rdoc - R2 * (ococ - r * r)
    t2 = (-rdoc - np.sqrt(h2)) / R2
    # Misses are NaN (negative discriminant), which never wins the depth test.
    return np.where(side, t, t2).astype(f, copy=False)

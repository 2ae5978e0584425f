"""Active-stereo depth model (RealSense D4xx): ideal depth (metres) to a mono16 millimetre image.

Applied in this order, every parameter in `Sensor` (kind "active_stereo"):
1. Occlusion: a surface point the second imager cannot see (`projector_x_m` is its position)
   has no match; beside a foreground edge this leaves a band f·b·(1/z_fg − 1/z_bg) px wide on the
   side away from it, and the image border on that side has its own invalid band f·b/z px wide.
2. Edge fattening: the matching window takes the nearer surface inside it, so background pixels
   within `fatten_px` of a nearer surface read the nearer depth (silhouettes grow by ~fatten_px).
3. Flying pixels: edge pixels, with `flying_p`, read a depth between the two sides of the edge.
4. Disparity noise: d = f·b/z + N(0, disparity_sigma_px²) (spatially correlated like the window),
   rounded to 1/subpixel px and back, so sigma_z = z²·disparity_sigma_px / (f·b) grows with z².
5. Holes (0): clustered speckle holes over `speckle_frac` of the image (a smooth random field
   above its quantile), edge dropouts, isolated holes, and readings outside [min, max] range.
"""

from __future__ import annotations

from statistics import NormalDist

import cv2
import numpy as np

from .noise import BIG, bank_window, edge_mask, mixed_pixels, range_cut, shadow_mask, thin_pixels
from .sensor import Sensor

__all__ = ["stereo_noise"]


def stereo_noise(z: np.ndarray, sensor: Sensor, rng: np.random.Generator, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """uint16 millimetre image from ideal depth z (metres, float32, inf = nothing)."""
    h, w = z.shape
    zf = np.minimum(z, BIG)
    bad = shadow_mask(zf, sensor)
    u = np.arange(w, dtype=np.float32)[None, :] + np.float32(origin[0])
    reach = np.float32(sensor.fx * abs(sensor.projector_x_m)) / zf
    if sensor.projector_x_m >= 0:
        bad |= u < reach
    else:
        bad |= u > np.float32(sensor.width - 1) - reach
    zz = zf
    if sensor.fatten_px > 0:
        k = 2 * sensor.fatten_px + 1
        near = cv2.erode(zf, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        zz = np.where(near < zf * np.float32(1.0 - sensor.edge_rel_jump), near, zf)
    edges = edge_mask(zz, sensor.edge_rel_jump)
    eidx = np.flatnonzero(edges)
    if eidx.size:
        r = rng.random((3, eidx.size), dtype=np.float32)
        fly = eidx[r[0] < sensor.flying_p]
        if fly.size:
            zz = zz.copy()
            zz.ravel()[fly] = mixed_pixels(zf, fly, rng)
        drop = r[1] < sensor.edge_dropout_p
        if sensor.thin_px > 0 and sensor.thin_dropout_p > 0:
            drop |= thin_pixels(zf, eidx, sensor.edge_rel_jump) & (r[2] < sensor.thin_dropout_p)
        bad.ravel()[eidx[drop]] = True
    fb = np.float32(sensor.fb)
    sub = np.float32(sensor.subpixel)
    disp = fb / zz + np.float32(sensor.disparity_sigma_px) * bank_window(rng, (h, w), sensor.noise_corr, sensor.noise_corr_px)
    q = np.rint(disp * sub)
    np.maximum(q, np.float32(1.0), out=q)
    mm = np.rint(np.float32(1000.0) * fb * sub / q)
    bad |= zz >= BIG
    bad |= range_cut(mm, sensor)
    if sensor.speckle_frac > 0:
        t = np.float32(NormalDist().inv_cdf(1.0 - sensor.speckle_frac))
        bad |= bank_window(rng, (h, w), 1.0, sensor.speckle_px) > t
    if sensor.hole_p > 0:
        n = rng.binomial(h * w, sensor.hole_p)
        bad.ravel()[rng.integers(0, h * w, n)] = True
    mm[bad] = 0
    return mm.astype(np.uint16)

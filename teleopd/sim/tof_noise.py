"""Time-of-flight depth model (Azure Kinect / Orbbec Femto NFOV): ideal depth to mono16 millimetres.

Applied in this order, every parameter in `Sensor` (kind "tof"); the illuminator sits beside the
lens, so there are no shadow bands:
1. Multipath: light reaching a pixel also by way of a farther surface nearby lengthens the path,
   so pixels near a farther surface read farther: + multipath_gain · (blur(z) − z) with a Gaussian of
   `multipath_px`, clipped to [0, multipath_max_m] (the rims of a hand in front of the body).
2. Flying pixels: depth-edge pixels, with `flying_p`, read a mix of the two sides of the edge.
3. Noise: N(0, σ²), σ = (tof_sigma_a_mm + tof_sigma_b_mm·z) / sqrt(albedo·cos θ), θ the incidence
   angle from the ideal depth's slope (weak returns are noisier).
4. Dropouts (0): the return amplitude albedo·cos θ / z² (with 25 % per-pixel spread) below
   `min_amplitude` (dark materials, grazing surfaces, far away), edge dropouts, isolated holes,
   and everything outside [min_range, max_range] (the range cut: no wrap-around readings).
"""

from __future__ import annotations

import cv2
import numpy as np

from .noise import BIG, bank_window, edge_mask, mixed_pixels, range_cut
from .sensor import Sensor

__all__ = ["tof_noise"]


def incidence_cos(z: np.ndarray, fx: float, edges: np.ndarray) -> np.ndarray:
    """cos θ between the ray and the surface normal from the slope of z (1 on depth edges)."""
    gy, gx = np.gradient(z)
    tan2 = (gx * gx + gy * gy) * (np.float32(fx) / z) ** 2
    cos = np.float32(1.0) / np.sqrt(np.float32(1.0) + tan2)
    cos[edges] = 1.0
    return cos


def tof_noise(z: np.ndarray, sensor: Sensor, rng: np.random.Generator, albedo: np.ndarray | None = None) -> np.ndarray:
    """uint16 millimetre image from ideal depth z (metres, float32, inf = nothing)."""
    h, w = z.shape
    zf = np.minimum(z, BIG)
    nothing = zf >= BIG
    zc = np.minimum(zf, np.float32(sensor.max_range_m + 1.0))  # so "nothing" does not dominate the blur
    edges = edge_mask(zc, sensor.edge_rel_jump)
    zz = zc.copy()
    if sensor.multipath_gain > 0:
        blur = cv2.GaussianBlur(zc, (0, 0), sensor.multipath_px)
        zz += np.clip(np.float32(sensor.multipath_gain) * (blur - zc), 0.0, np.float32(sensor.multipath_max_m))
    eidx = np.flatnonzero(edges)
    bad = nothing.copy()
    if eidx.size:
        r = rng.random((2, eidx.size), dtype=np.float32)
        fly = eidx[r[0] < sensor.flying_p]
        if fly.size:
            zz.ravel()[fly] = mixed_pixels(zc, fly, rng)
        bad.ravel()[eidx[r[1] < sensor.edge_dropout_p]] = True
    cos = incidence_cos(zc, sensor.fx, edges)
    refl = cos if albedo is None else cos * albedo.astype(np.float32)
    sig = (np.float32(sensor.tof_sigma_a_mm * 1e-3) + np.float32(sensor.tof_sigma_b_mm * 1e-3) * zz)
    sig /= np.sqrt(np.maximum(refl, np.float32(0.05)))
    zn = zz + sig * bank_window(rng, (h, w), sensor.noise_corr, sensor.noise_corr_px)
    amp = refl / (zc * zc) * (np.float32(1.0) + np.float32(0.25) * bank_window(rng, (h, w), 0.0, 0.0))
    bad |= amp < np.float32(sensor.min_amplitude)
    mm = np.rint(np.maximum(zn, np.float32(0.0)) * np.float32(1000.0))
    bad |= range_cut(mm, sensor)
    if sensor.hole_p > 0:
        n = rng.binomial(h * w, sensor.hole_p)
        bad.ravel()[rng.integers(0, h * w, n)] = True
    mm[bad] = 0
    return mm.astype(np.uint16)

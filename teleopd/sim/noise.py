"""Depth sensor models: ideal depth (metres) to a mono16 millimetre image with its artefacts.

`apply_noise` picks the model by `Sensor.kind`: structured light (here), active stereo
(stereo_noise.py) or time of flight (tof_noise.py). The structured-light model (Kinect v1) is
applied in this order, every parameter in `Sensor`:
0. (optional, gap_fill_px > 1) foreground fattening: narrow background gaps between foreground
   parts (between spread fingers) fill with foreground depth, as block matching does.
1. IR shadow: a surface point the projector cannot see (another surface in front of it on the
   projector's ray, same image row since the baseline is horizontal) gets no reading. The band it
   leaves beside a foreground edge is f·b·(1/z_fg − 1/z_bg) px wide, on the side away from the
   projector (Kinect v1: image left).
2. Lateral edge jitter: pixels at a depth edge take a random 8-neighbour's depth, so silhouettes
   wander by about a pixel from frame to frame.
3. Axial noise and disparity quantization: z + N(0, s²) is converted to disparity f·b/z, rounded
   to 1/8 px and back. Half of the noise variance is spatially smooth over ~1.5 px (block matching
   makes neighbouring pixels err together), half is white. s is chosen so the total spread (noise plus quantization, s² + q²/12 with q
   the depth quantum) equals sigma_z = 1.2 mm + 1.9 mm·(z − 0.4 m)²/m² (Nguyen, Izadi & Lovell 2012).
4. Dropouts (0 = no reading): edge pixels with edge_dropout_p, structures at most thin_px wide
   across a depth edge (distant fingers) with thin_dropout_p, random isolated holes, and anything
   outside [min_range, max_range] after noise.
"""

from __future__ import annotations

import numpy as np

from .sensor import Sensor


_BANK_SIDE = 2048
_banks: dict[tuple[float, float], np.ndarray] = {}


def noise_bank(corr: float, corr_px: float) -> np.ndarray:
    """A fixed 2048×2048 field of unit-variance noise: a fraction `corr` of the variance is smooth
    over ~corr_px pixels (Kinect v1 matches 9×9 blocks, so neighbouring depths err together), the
    rest is white. Cached; deterministic."""
    key = (float(corr), float(corr_px))
    if key not in _banks:
        import cv2

        g = np.random.default_rng(0x5EED)
        white = g.standard_normal((_BANK_SIDE, _BANK_SIDE), dtype=np.float32)
        field = white
        if corr > 0 and corr_px > 0:
            smooth = cv2.GaussianBlur(g.standard_normal((_BANK_SIDE, _BANK_SIDE), dtype=np.float32), (0, 0), corr_px)
            smooth /= smooth.std()
            field = np.float32(np.sqrt(1 - corr)) * white + np.float32(np.sqrt(corr)) * smooth
        field.setflags(write=False)
        _banks[key] = field
    return _banks[key]


def _normals(rng: np.random.Generator, shape: tuple[int, int], sensor: Sensor) -> np.ndarray:
    """Unit-variance noise for one image: a window at a random offset of the fixed bank (drawing
    307k normals afresh costs ~3 ms per VGA frame)."""
    return bank_window(rng, shape, sensor.noise_corr, sensor.noise_corr_px)


def bank_window(rng: np.random.Generator, shape: tuple[int, int], corr: float, corr_px: float) -> np.ndarray:
    """A (h, w) window at a random offset of noise_bank(corr, corr_px) (read-only)."""
    h, w = shape
    if h > _BANK_SIDE or w > _BANK_SIDE:
        return rng.standard_normal(shape, dtype=np.float32)
    bank = noise_bank(corr, corr_px)
    oy = int(rng.integers(0, _BANK_SIDE - h + 1))
    ox = int(rng.integers(0, _BANK_SIDE - w + 1))
    return bank[oy:oy + h, ox:ox + w]


BIG = np.float32(1e3)  # stands for "no surface" inside the model (finite, so arithmetic stays cheap)


def shadow_mask(z: np.ndarray, sensor: Sensor) -> np.ndarray:
    """Pixels the projector cannot illuminate (z: metres, no surface = BIG or inf)."""
    flip = sensor.projector_x_m < 0  # mirror rows so the projector is always on the right
    zr = z[:, ::-1] if flip else z
    w = z.shape[1]
    up = np.arange(w, dtype=np.float32)[None, :] - np.float32(sensor.fx * abs(sensor.projector_x_m)) / zr
    # Shadowed iff some pixel further from the projector maps to a projector column at or before
    # this one's: that pixel is nearer and blocks the projector's ray to this one.
    m = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
    shadow = np.zeros(z.shape, dtype=bool)
    np.greater(up[:, :-1], m[:, 1:] + np.float32(0.25), out=shadow[:, :-1])
    return shadow[:, ::-1] if flip else shadow


def range_cut(mm: np.ndarray, sensor: Sensor) -> np.ndarray:
    """Pixels whose reading lies outside [min_range, max_range]."""
    return (mm < np.float32(sensor.min_range_m * 1000.0)) | (mm > np.float32(sensor.max_range_m * 1000.0))


def mixed_pixels(z: np.ndarray, idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Depths between the nearest and farthest 3×3 neighbour of the flat indices idx ("flying
    pixels": one pixel's footprint straddles an edge); where the far side is nothing, the near one."""
    import cv2

    k = np.ones((3, 3), np.uint8)
    lo = cv2.erode(z, k).ravel()[idx]
    hi = cv2.dilate(z, k).ravel()[idx]
    hi = np.where(hi >= BIG, lo, hi)
    return lo + rng.random(idx.size, dtype=np.float32) * (hi - lo)


def edge_mask(z: np.ndarray, rel: float) -> np.ndarray:
    """Pixels on either side of a depth step larger than rel·z (z finite, BIG = nothing)."""
    r = np.float32(rel)
    e = np.zeros(z.shape, dtype=bool)
    dh = np.abs(z[:, 1:] - z[:, :-1]) > r * np.minimum(z[:, 1:], z[:, :-1])
    dv = np.abs(z[1:, :] - z[:-1, :]) > r * np.minimum(z[1:, :], z[:-1, :])
    e[:, 1:] |= dh
    e[:, :-1] |= dh
    e[1:, :] |= dv
    e[:-1, :] |= dv
    return e


def thin_pixels(z: np.ndarray, idx: np.ndarray, rel: float) -> np.ndarray:
    """Which of the flat pixel indices idx belong to structures at most 2 px wide (z finite)."""
    h, w = z.shape
    pad = np.pad(z, 2, mode="edge").ravel()
    W = w + 4
    pidx = (idx // w + 2) * W + (idx % w + 2)
    c = pad[pidx] * np.float32(1.0 + rel)
    out = np.zeros(idx.size, dtype=bool)
    for step in (1, W):  # horizontal, vertical
        f1m, f1p = pad[pidx - step] > c, pad[pidx + step] > c
        f2m, f2p = pad[pidx - 2 * step] > c, pad[pidx + 2 * step] > c
        out |= (f1m & f1p) | (f1m & f2p) | (f2m & f1p)
    return out


def fill_gaps(z: np.ndarray, px: int) -> np.ndarray:
    """Grey closing of disparity with a px×px square: narrow background gaps take the depth of the
    foreground around them (block-matching fattening); z finite (BIG = nothing)."""
    import cv2

    near = np.float32(1.0) / z
    near = cv2.morphologyEx(near, cv2.MORPH_CLOSE, np.ones((px, px), np.uint8))
    return np.float32(1.0) / near


def apply_noise(z: np.ndarray, sensor: Sensor, rng: np.random.Generator, origin: tuple[int, int] = (0, 0),
                albedo: np.ndarray | None = None) -> np.ndarray:
    """uint16 millimetre image from ideal depth z (metres, float32, inf = nothing).

    origin: (u, v) of z's first pixel in the full image (stereo's invalid border band depends on
    it); albedo: per-pixel near-infrared reflectance (time of flight; None = 1 everywhere).
    """
    if sensor.kind == "active_stereo":
        from .stereo_noise import stereo_noise

        return stereo_noise(z, sensor, rng, origin)
    if sensor.kind == "tof":
        from .tof_noise import tof_noise

        return tof_noise(z, sensor, rng, albedo)
    if sensor.kind != "structured_light":
        raise ValueError(f"unknown sensor kind {sensor.kind!r} (known: structured_light, active_stereo, tof)")
    return structured_light_noise(z, sensor, rng)


def structured_light_noise(z: np.ndarray, sensor: Sensor, rng: np.random.Generator) -> np.ndarray:
    """The Kinect v1 model of the module docstring."""
    h, w = z.shape
    zf = np.minimum(z, BIG)
    if sensor.gap_fill_px > 1:
        zf = fill_gaps(zf, sensor.gap_fill_px)
    shadow = shadow_mask(zf, sensor)
    edges = edge_mask(zf, sensor.edge_rel_jump)
    eidx = np.flatnonzero(edges)
    drop = np.zeros(eidx.size, dtype=bool)
    zz = zf.copy()
    if eidx.size:
        r = rng.random((3, eidx.size), dtype=np.float32)
        if sensor.edge_jitter_p > 0:
            pick = r[0] < sensor.edge_jitter_p
            pv, pu = np.divmod(eidx[pick], w)
            dv = rng.integers(-1, 2, pv.size)
            du = rng.integers(-1, 2, pv.size)
            zz.ravel()[eidx[pick]] = zf[np.clip(pv + dv, 0, h - 1), np.clip(pu + du, 0, w - 1)]
        drop = r[1] < sensor.edge_dropout_p
        if sensor.thin_px > 0 and sensor.thin_dropout_p > 0:
            drop |= thin_pixels(zf, eidx, sensor.edge_rel_jump) & (r[2] < sensor.thin_dropout_p)
    # Axial noise in depth, then disparity quantization; s_add makes the total spread sigma_z.
    a, b, z0 = sensor.sigma_a_mm * 1e-3, sensor.sigma_b_mm * 1e-3, sensor.sigma_z0_m
    fb = np.float32(sensor.fb)
    sub = np.float32(sensor.subpixel)
    sig = np.float32(a) + np.float32(b) * (zz - np.float32(z0)) ** 2
    q2 = zz * zz / (fb * sub)
    q2 *= q2
    var = sig * sig - q2 * np.float32(1.0 / 12.0)
    np.maximum(var, np.float32(0.0), out=var)
    zn = zz + np.sqrt(var) * _normals(rng, (h, w), sensor)
    np.maximum(zn, np.float32(0.05), out=zn)
    disp = np.rint(fb * sub / zn)  # disparity in 1/8 px units
    np.maximum(disp, np.float32(1.0), out=disp)
    mm = np.rint(np.float32(1000.0) * fb * sub / disp)
    bad = shadow
    bad |= zz >= BIG
    bad |= mm < np.float32(sensor.min_range_m * 1000.0)
    bad |= mm > np.float32(sensor.max_range_m * 1000.0)
    bad.ravel()[eidx[drop]] = True
    if sensor.hole_p > 0:
        n = rng.binomial(h * w, sensor.hole_p)
        bad.ravel()[rng.integers(0, h * w, n)] = True
    mm[bad] = 0
    return mm.astype(np.uint16)

"""Domain randomization of raw depth windows: sensor effects drawn from ranges, not one noise model.

A model trained on one simulator's noise model learns that noise. Here each training window gets,
before it is cropped, effects whose strengths are drawn per window from ranges wide enough to hold
every sensor profile in `teleopd.sim.profiles` and more (ranges from the data sheets the profiles
cite, not from any held-out data):

  depth noise      σ(z) = σ0 + k·z² (z in m), σ0 up to 4 mm, k up to 7 mm/m² (D435 ≈ 4, Kinect v1
                   ≈ 2.8, Azure ≈ 1), spatially correlated over up to 2 px
  quantization     depth steps of c·z² mm, c up to 3 (Kinect v1's disparity steps ≈ 2.6 at 1 m)
  dropouts, holes  single pixels (up to 3 %) and up to 3 blobs of 1–4 px radius
  edges            at depth jumps > 50 mm: dropout (up to 40 %) and flying pixels (up to 40 %),
                   a reading between the two sides of the jump
  silhouette       the nearer surface dilated or eroded by up to 2 px (stereo fattening, ToF loss)
  blur             normalized Gaussian blur of up to 1.2 px (mixed pixels at edges)
  scale            the crop camera's focal length × 0.87–1.06: the hand 6 % smaller to 15 % larger

Each effect is applied with probability `p_each`, so un-randomized windows stay in the mix.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["DepthRandomization", "randomize"]

EDGE_JUMP_MM = 50.0


@dataclass(frozen=True)
class DepthRandomization:
    """Ranges (low, high) of each effect's strength; each effect is on with probability p_each."""

    p_each: float = 0.5
    noise_sigma0_mm: tuple[float, float] = (0.0, 4.0)
    noise_k_mm: tuple[float, float] = (0.0, 7.0)
    noise_corr_px: tuple[float, float] = (0.0, 2.0)
    quant_c: tuple[float, float] = (0.0, 3.0)
    dropout_p: tuple[float, float] = (0.0, 0.03)
    holes: tuple[int, int] = (1, 3)
    hole_radius_px: tuple[float, float] = (1.0, 4.0)
    edge_dropout_p: tuple[float, float] = (0.0, 0.4)
    flying_p: tuple[float, float] = (0.0, 0.4)
    morph_px: tuple[int, int] = (-2, 2)  # < 0 erodes the nearer surface, > 0 dilates it
    blur_px: tuple[float, float] = (0.3, 1.2)
    scale: tuple[float, float] = (0.87, 1.06)


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def randomize(window: np.ndarray, rng: np.random.Generator,
              params: DepthRandomization = DepthRandomization()) -> tuple[np.ndarray, float]:
    """(randomized uint16 window in mm, focal-length factor for the crop camera)."""
    on = lambda: rng.random() < params.p_each  # noqa: E731
    z = window.astype(np.float32)
    valid = z > 0
    if on() and (sigma := _u(rng, params.blur_px)) > 0.05:  # blur first: optics mix before the noise
        v = valid.astype(np.float32)
        num = cv2.GaussianBlur(z * v, (0, 0), sigma)
        den = cv2.GaussianBlur(v, (0, 0), sigma)
        z = np.where(valid, num / np.maximum(den, 1e-6), 0.0).astype(np.float32)
    if on():
        r = int(rng.integers(params.morph_px[0], params.morph_px[1] + 1))
        if r:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(r) + 1, 2 * abs(r) + 1))
            if r > 0:  # nearer surfaces grow: a min filter, holes counting as far
                far = np.where(valid, z, np.float32(65535.0))
                z = cv2.erode(far, kernel)
                valid = z < 65535.0
                z = np.where(valid, z, 0.0).astype(np.float32)
            else:  # nearer surfaces shrink: a max filter over readings; holes stay holes
                z = np.where(valid, cv2.dilate(z, kernel), 0.0).astype(np.float32)
    if on():
        zmax = cv2.dilate(np.where(valid, z, 0.0).astype(np.float32), np.ones((3, 3), np.uint8))
        zmin = cv2.erode(np.where(valid, z, np.float32(65535.0)).astype(np.float32), np.ones((3, 3), np.uint8))
        edge = valid & (zmax - zmin > EDGE_JUMP_MM) & (zmin < 65535.0)
        fly = edge & (rng.random(z.shape) < _u(rng, params.flying_p))
        mix = rng.random(z.shape).astype(np.float32)
        z = np.where(fly, zmin + mix * (zmax - zmin), z).astype(np.float32)
        drop = edge & ~fly & (rng.random(z.shape) < _u(rng, params.edge_dropout_p))
        valid &= ~drop
    if on():
        zm = z / 1000.0
        sigma = _u(rng, params.noise_sigma0_mm) + _u(rng, params.noise_k_mm) * zm * zm
        field = rng.standard_normal(z.shape).astype(np.float32)
        corr = _u(rng, params.noise_corr_px)
        if corr > 0.3:
            field = cv2.GaussianBlur(field, (0, 0), corr)
            field /= max(float(field.std()), 1e-6)
        z = z + sigma * field
    if on():
        zm = z / 1000.0
        step = np.maximum(_u(rng, params.quant_c) * zm * zm, 1.0)
        z = np.round(z / step) * step
    if on():
        valid &= rng.random(z.shape) >= _u(rng, params.dropout_p)
        h, w = z.shape
        mask = np.zeros(z.shape, np.uint8)
        for _ in range(int(rng.integers(params.holes[0], params.holes[1] + 1))):
            c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.circle(mask, c, int(round(_u(rng, params.hole_radius_px))), 1, -1)
        valid &= mask == 0
    out = np.where(valid, np.clip(z, 1.0, 65535.0), 0.0)
    scale = _u(rng, params.scale) if on() else 1.0
    return out.astype(np.uint16), scale

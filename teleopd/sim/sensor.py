"""A depth sensor: intrinsics, range, its measuring principle and the parameters of its noise model."""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sensor:
    """A depth camera (defaults: the Kinect v1 structured-light depth stream, 640×480 at 30 fps).

    Frames: the optical frame (x right, y down, z forward, metres). The IR projector sits on the
    optical x axis at `projector_x_m` (Kinect v1: 7.5 cm to the camera's right, so IR shadows fall
    on the image-left side of foreground objects, the side facing away from the projector). For
    active stereo it is the second imager (occlusion bands); time of flight has none (0).
    `kind` picks the noise model (noise.py); profiles.py holds the named real sensors.
    """

    name: str = "kinect_v1"
    kind: str = "structured_light"  # structured_light | active_stereo | tof
    width: int = 640
    height: int = 480
    fx: float = 580.0  # px
    fy: float = 580.0  # px
    cx: float = 319.5  # px
    cy: float = 239.5  # px
    baseline_m: float = 0.075  # projector-camera distance
    projector_x_m: float = 0.075  # signed projector position on the optical x axis
    min_range_m: float = 0.8  # nearer than this: no reading (0)
    max_range_m: float = 4.0  # farther than this: no reading (0)
    subpixel: int = 8  # disparity quantization: 1/8 px (Kinect v1)
    # Axial noise sigma_z = a + b * (z - z0)^2 (Nguyen, Izadi & Lovell 2012), a and b in mm, z in m.
    # This is the total per-pixel standard deviation, quantization included.
    sigma_a_mm: float = 1.2
    sigma_b_mm: float = 1.9
    sigma_z0_m: float = 0.4
    noise_corr: float = 0.5  # fraction of the axial noise variance that is spatially correlated
    noise_corr_px: float = 1.5  # its correlation length (Gaussian sigma, px)
    # Block matching fattens the foreground: background gaps narrower than this (px) between
    # foreground parts fill with foreground depth (grey closing of disparity). 0 = off (the default,
    # because the shipped models were trained without it); 3 merges spread fingers beyond ~3 m.
    gap_fill_px: int = 0
    edge_rel_jump: float = 0.03  # a neighbour step > this fraction of z is a depth edge
    edge_jitter_p: float = 0.5  # edge pixel takes a random neighbour's value (lateral noise ~1 px)
    edge_dropout_p: float = 0.3  # edge pixel reads 0
    hole_p: float = 0.0005  # isolated 0 readings anywhere
    thin_px: int = 2  # structures at most this many px wide across a depth edge usually vanish
    thin_dropout_p: float = 0.7
    # Active stereo (kind "active_stereo", stereo_noise.py): sub-pixel disparity noise, so sigma_z
    # grows with z^2; the matching window fattens foreground into the background beside it; mixed
    # ("flying") pixels at edges; clustered speckle holes where matching fails.
    disparity_sigma_px: float = 0.08
    fatten_px: int = 2
    flying_p: float = 0.3  # edge pixel takes a depth between foreground and background
    speckle_frac: float = 0.01  # fraction of the image in speckle holes
    speckle_px: float = 2.0  # their size (smoothing of the field that is thresholded)
    # Time of flight (kind "tof", tof_noise.py): sigma_z = (a + b z) / sqrt(albedo cos θ); multipath
    # pulls pixels near a farther surface back by up to `multipath_max_m`; reflectance dropouts when
    # albedo cos θ / z^2 falls below `min_amplitude`; nothing beyond max_range_m (the range cut).
    tof_sigma_a_mm: float = 1.0
    tof_sigma_b_mm: float = 1.2  # per metre
    multipath_gain: float = 0.15
    multipath_px: float = 3.0
    multipath_max_m: float = 0.04
    min_amplitude: float = 0.02  # albedo · cos θ / z² (z in m) below this reads 0

    @property
    def context_px(self) -> int:
        """Pixels of ideal depth the noise model reads around a pixel (besides shadow casters)."""
        if self.kind == "active_stereo":
            return max(3, self.fatten_px + 2)
        if self.kind == "tof":
            return max(3, int(math.ceil(3 * self.multipath_px)) + 1)
        return 3

    @property
    def intrinsics(self) -> dict[str, float]:
        """The DepthFrame intrinsics map."""
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}

    @property
    def fb(self) -> float:
        """Focal length times baseline (px·m): disparity = fb / z."""
        return self.fx * self.baseline_m

    def sigma_z(self, z_m: np.ndarray | float) -> np.ndarray | float:
        """Axial noise standard deviation (metres) at depth z (metres), head-on at albedo 1."""
        z = np.asarray(z_m)
        if self.kind == "active_stereo":
            return z * z * self.disparity_sigma_px / self.fb
        if self.kind == "tof":
            return (self.tof_sigma_a_mm + self.tof_sigma_b_mm * z) * 1e-3
        return (self.sigma_a_mm + self.sigma_b_mm * (z - self.sigma_z0_m) ** 2) * 1e-3

    def quantum_m(self, z_m: np.ndarray | float) -> np.ndarray | float:
        """Depth step (metres) of one disparity quantum at depth z: z^2 / (fb * subpixel)."""
        return np.asarray(z_m) ** 2 / (self.fb * self.subpixel)

    def scaled(self, factor: float) -> "Sensor":
        """The same sensor at another resolution (e.g. 0.5 for 320×240); geometry is unchanged."""
        return dataclasses.replace(
            self, width=int(round(self.width * factor)), height=int(round(self.height * factor)),
            fx=self.fx * factor, fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5, cy=(self.cy + 0.5) * factor - 0.5,
        )

    def project(self, p: np.ndarray) -> np.ndarray:
        """Pixel (u, v) of optical-frame points (..., 3)."""
        p = np.asarray(p, dtype=np.float64)
        return np.stack([self.fx * p[..., 0] / p[..., 2] + self.cx, self.fy * p[..., 1] / p[..., 2] + self.cy], -1)

    def rays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-pixel ray (X, Y, 1) components X, Y and |ray|^2, float32 (H, W); cached, read-only."""
        return _rays(self.width, self.height, self.fx, self.fy, self.cx, self.cy)


@functools.lru_cache(maxsize=8)
def _rays(w: int, h: int, fx: float, fy: float, cx: float, cy: float):
    u = (np.arange(w, dtype=np.float64) - cx) / fx
    v = (np.arange(h, dtype=np.float64) - cy) / fy
    X, Y = np.meshgrid(u.astype(np.float32), v.astype(np.float32))
    R2 = (X * X + Y * Y + 1.0).astype(np.float32)
    for a in (X, Y, R2):
        a.setflags(write=False)
    return X, Y, R2

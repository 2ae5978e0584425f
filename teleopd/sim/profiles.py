"""Named sensor profiles: resolution, intrinsics, range and noise model of real depth cameras.

    kinect_v1          structured light, 640×480, f 580 px, 0.8–4.0 m (the default; Sensor())
    realsense_d435     active stereo, 848×480, f 425 px, 50 mm baseline, 0.3–6.0 m
    azure_kinect_nfov  time of flight, 640×576, f 504 px, 0.5–3.86 m (NFOV unbinned)

Values from the vendors' data sheets where they give one (resolution, field of view, baseline,
operating range); the noise parameters are set so the models' spreads match the published
figures: D435 RMS error ≲ 2 % at 2 m (sub-pixel ~0.08 px), Azure Kinect random error σ ≤ 17 mm
(a few mm at 1–3 m on matte skin).
"""

from __future__ import annotations

from .sensor import Sensor

__all__ = ["PROFILES", "DEFAULT_PROFILE", "profile"]

DEFAULT_PROFILE = "kinect_v1"

PROFILES: dict[str, Sensor] = {
    "kinect_v1": Sensor(),
    "realsense_d435": Sensor(
        name="realsense_d435", kind="active_stereo", width=848, height=480, fx=425.0, fy=425.0, cx=423.5, cy=239.5,
        baseline_m=0.05, projector_x_m=0.05, min_range_m=0.3, max_range_m=6.0, subpixel=32,
        noise_corr=0.7, noise_corr_px=2.0, edge_jitter_p=0.0, edge_dropout_p=0.1, hole_p=0.0005,
        thin_px=2, thin_dropout_p=0.4, disparity_sigma_px=0.08, fatten_px=2, flying_p=0.3,
        speckle_frac=0.01, speckle_px=2.0),
    "azure_kinect_nfov": Sensor(
        name="azure_kinect_nfov", kind="tof", width=640, height=576, fx=504.0, fy=504.0, cx=319.5, cy=287.5,
        baseline_m=0.0, projector_x_m=0.0, min_range_m=0.5, max_range_m=3.86,
        noise_corr=0.2, noise_corr_px=1.0, edge_jitter_p=0.0, edge_dropout_p=0.15, hole_p=0.0005,
        thin_px=0, flying_p=0.4, tof_sigma_a_mm=1.0, tof_sigma_b_mm=1.2,
        multipath_gain=0.15, multipath_px=3.0, multipath_max_m=0.04, min_amplitude=0.02),
}


def profile(name: str) -> Sensor:
    """The Sensor of a named profile; ValueError naming the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown sensor profile {name!r} (known: {', '.join(PROFILES)})") from None

"""The crop settings a hand model is trained with and must run with, checked without loading the model.

Kept apart from teleopd.hand.crop (OpenCV) so the daemon can check a configuration against a weights
file's header before READY without importing the crop code or the inference runtime.
"""

from __future__ import annotations

from typing import Mapping

from teleopd.config import HandConfig

PREPROCESSING = (
    "crop_k",
    "threshold_mm",
    "occluder_margin_mm",
    "surface_step_mm",
)  # the HandConfig fields that change a crop (numbers; hand.orient is checked beside them)
ORIENTS = ("none", "forearm")
KINECT_V1_FX = 580.0  # px: the focal length paper 1's K = 62 belongs to


def crop_settings(cfg: HandConfig) -> dict[str, float]:
    """The crop settings a model is trained with and must be run with (crop_k: the Kinect v1 K of S)."""
    out = {k: float(getattr(cfg, k)) for k in PREPROCESSING}
    if cfg.crop_half_m > 0:
        out["crop_k"] = cfg.crop_half_m * KINECT_V1_FX
    return out


def trained_settings(meta: Mapping[str, str]) -> dict[str, float]:
    """The crop settings recorded in a weights file's metadata (files from before the occluder measures: 0, off)."""
    return {k: float(meta[k] if k in ("crop_k", "threshold_mm") else meta.get(k, "0")) for k in PREPROCESSING}


def mismatch(representation: str, orient: str, trained: Mapping[str, float], cfg: HandConfig) -> str | None:
    """Why `cfg` would crop differently from a model trained this way, or None when it matches.

    K, T and the occluder measures change what a crop looks like: a silent mismatch would only show as
    a worse accuracy, so each is an error.
    """
    if cfg.representation != representation:
        return f"model was trained on {representation} crops, hand.representation is {cfg.representation!r}"
    if cfg.orient != orient:
        return f"model was trained on crops with orient = {orient!r}, hand.orient is {cfg.orient!r}"
    for key, configured in crop_settings(cfg).items():
        if abs(trained[key] - configured) > 1e-6:
            return (f"model was trained with {key} = {trained[key]:g}, hand.{key} is {configured:g} "
                    "(retrain, or point hand.model elsewhere)")
    return None

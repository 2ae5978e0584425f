"""Hand crop datasets of tools/make_hand_dataset.py, re-cropped exactly as the live pipeline crops."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from teleopd.config import HandConfig
from teleopd.hand.crop import SIDE, crop_hand
from teleopd_train.hand.randomize import DepthRandomization, randomize

__all__ = ["crop_all", "load"]


def _crop_point(uv, origin, scale: float, k: dict, z: float) -> tuple[float, float, float]:
    """The point at depth z that the crop camera k projects to full-frame pixel uv's crop pixel."""
    uc, vc = (uv[0] - origin[0]) * scale, (uv[1] - origin[1]) * scale
    return (uc - k["cx"]) * z / k["fx"], (vc - k["cy"]) * z / k["fy"], z


def crop_all(data: dict[str, np.ndarray], cfg: HandConfig = HandConfig(), progress: bool = False,
             randomization: DepthRandomization | None = None,
             seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(images (N, 50, 50) float32, ok, reason) of every stored window, cropped as the daemon crops.

    Each stored window is a nearest-neighbour resample of the full frame around the SKELETON hand
    joint; a crop-space camera (fx·scale, (cx − u0)·scale) makes `crop_hand` (whose window is
    L = fx·S/d) see the window as it would see the full frame, so training and the daemon share one
    preprocessing. With `randomization`, window i is first randomized by the generator [seed, i].
    """
    sensor = json.loads(str(data["sensor"]))
    crops = data["crops"]
    n = len(crops)
    images = np.zeros((n, SIDE, SIDE), np.float32)
    ok = np.zeros(n, bool)
    reasons = np.empty(n, dtype=object)
    fx, fy, cx, cy = sensor["fx"], sensor["fy"], sensor["cx"], sensor["cy"]
    elbows = data.get("elbow_uv")
    if cfg.orient == "forearm" and elbows is None:
        raise ValueError("hand.orient = 'forearm' needs a dataset with elbow_uv (tools/make_hand_dataset.py)")
    for i in tqdm(range(n), desc="crop", disable=not progress, leave=False, unit="img"):
        window, f = crops[i], 1.0
        if randomization is not None:
            window, f = randomize(window, np.random.default_rng([seed, i]), randomization)
        s = float(data["scale"][i])
        u0, v0 = (float(c) for c in data["origin"][i])
        k = {"fx": fx * s * f, "fy": fy * s * f, "cx": (cx - u0) * s, "cy": (cy - v0) * s}
        z = float(data["hand_depth_m"][i])
        elbow = _crop_point(elbows[i], (u0, v0), s, k, z) if elbows is not None else None
        crop = crop_hand(window, k, _crop_point(data["hand_uv"][i], (u0, v0), s, k, z), cfg, elbow)
        reasons[i] = crop.reason
        if crop.ok:
            images[i], ok[i] = crop.image, True
    return images, ok, reasons.astype(str)


def load(path: str | Path, cfg: HandConfig = HandConfig(), progress: bool = False) -> dict[str, np.ndarray]:
    """Arrays of the dataset plus "image" (N, 50, 50) float32, "ok" (crop succeeded) and "reason"."""
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    data["image"], data["ok"], data["reason"] = crop_all(data, cfg, progress)
    return data

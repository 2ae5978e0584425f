"""Hand crop datasets of tools/make_hand_dataset.py, re-cropped exactly as the live pipeline crops."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from teleopd.config import HandConfig
from teleopd.hand.crop import SIDE, crop_hand


def load(path: str | Path, cfg: HandConfig = HandConfig(), progress: bool = False) -> dict[str, np.ndarray]:
    """Arrays of the dataset plus "image" (N, 50, 50) float32 and "ok" (crop succeeded) and "reason".

    Each stored window is a nearest-neighbour resample of the full frame around the SKELETON hand
    joint; a crop-space camera (fx·scale, (cx − u0)·scale) makes `crop_hand` (whose window is
    L = fx·S/d) see the window as it would see the full frame, so training and the daemon share one
    preprocessing.
    """
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    sensor = json.loads(str(data["sensor"]))
    crops = data["crops"]
    n = len(crops)
    images = np.zeros((n, SIDE, SIDE), np.float32)
    ok = np.zeros(n, bool)
    reasons = np.empty(n, dtype=object)
    fx, fy, cx, cy = sensor["fx"], sensor["fy"], sensor["cx"], sensor["cy"]
    for i in tqdm(range(n), desc="crop", disable=not progress, leave=False, unit="img"):
        s = float(data["scale"][i])
        u0, v0 = (float(c) for c in data["origin"][i])
        u, v = (float(c) for c in data["hand_uv"][i])
        z = float(data["hand_depth_m"][i])
        k = {"fx": fx * s, "fy": fy * s, "cx": (cx - u0) * s, "cy": (cy - v0) * s}
        joint = ((u - cx) * z / fx, (v - cy) * z / fy, z)
        crop = crop_hand(crops[i], k, joint, cfg)
        reasons[i] = crop.reason
        if crop.ok:
            images[i], ok[i] = crop.image, True
    data["image"], data["ok"], data["reason"] = images, ok, reasons.astype(str)
    return data

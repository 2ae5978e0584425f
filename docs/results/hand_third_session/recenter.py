"""Does re-centring the crop on the hand's distance-transform peak help the shipped model (no retraining)?

    .venv/bin/python docs/results/hand_third_session/recenter.py data/hand20k_v2.npz [MODEL]
"""
import dataclasses, json, sys
import cv2, numpy as np, torch
from teleopd.config import HandConfig
from teleopd.hand.crop import SIDE, crop_hand
from teleopd.hand.classifier import HandClassifier
torch.set_num_threads(1)

def recentred(depth, k, joint, cfg, max_frac):
    c = crop_hand(depth, k, joint, cfg)
    if not c.ok or max_frac <= 0:
        return c
    fg = (c.image > 0).astype(np.uint8)
    dt = cv2.distanceTransform(np.pad(fg, 1), cv2.DIST_L2, 3)[1:-1, 1:-1]
    _, _, _, (px, py) = cv2.minMaxLoc(dt)
    half = (c.box[2] - c.box[0]) / 2
    du = (px + 0.5 - SIDE / 2) * (2 * half / SIDE); dv = (py + 0.5 - SIDE / 2) * (2 * half / SIDE)
    lim = max_frac * half
    du, dv = float(np.clip(du, -lim, lim)), float(np.clip(dv, -lim, lim))
    if abs(du) < 1 and abs(dv) < 1:
        return c
    u, v = c.pixel[0] + du, c.pixel[1] + dv
    z = joint[2]
    j2 = ((u - k["cx"]) * z / k["fx"], (v - k["cy"]) * z / k["fy"], z)
    c2 = crop_hand(depth, k, j2, cfg)
    return c2 if c2.ok else c

def load(path, cfg, max_frac):
    with np.load(path) as z: data = {kk: z[kk] for kk in z.files}
    sensor = json.loads(str(data["sensor"]))
    fx, fy, cx, cy = sensor["fx"], sensor["fy"], sensor["cx"], sensor["cy"]
    idx = np.flatnonzero(data["split"] == 1)
    imgs, keep = [], []
    for i in idx:
        s = float(data["scale"][i]); u0, v0 = (float(c) for c in data["origin"][i]); u, v = (float(c) for c in data["hand_uv"][i]); z = float(data["hand_depth_m"][i])
        k = {"fx": fx * s, "fy": fy * s, "cx": (cx - u0) * s, "cy": (cy - v0) * s}
        joint = ((u - cx) * z / fx, (v - cy) * z / fy, z)
        c = recentred(data["crops"][i], k, joint, dataclasses.replace(cfg, crop_k=cfg.crop_k * s), max_frac)
        if c.ok: imgs.append(c.image); keep.append(i)
    return np.stack(imgs), np.array(keep), data

clf = HandClassifier.load(None if len(sys.argv) < 3 else sys.argv[2])
cfg = HandConfig()
for frac in [0.0, 0.25, 0.5]:
    x, keep, data = load(sys.argv[1], cfg, frac)
    p = clf.predict_batch(x)
    pred = (p >= 0.5).astype(int); y = data["label"][keep]; err = data["hand_error"][keep]
    acc = pred == y
    print(f"max shift {frac} L: all {100*acc.mean():.2f}% ({len(y)})  skeleton error {100*acc[err].mean():.2f}% ({err.sum()})  none {100*acc[~err].mean():.2f}%", flush=True)

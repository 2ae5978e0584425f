"""Where a hand model errs: held-out accuracy broken down by what the simulator knows about each crop.

    .venv/bin/python tools/hand_errors.py --data data/hand20k_v2.npz
    .venv/bin/python tools/hand_errors.py --data data/hand20k_v2.npz --model other.safetensors
    .venv/bin/python tools/hand_errors.py --data data/hand20k_v2.npz --split train   # how well it fits its own people

The crops are cut with the model's own settings (K, T, occluder measures: its metadata).

Factors: hand depth, visible hand pixels, finger and palm view angles, pose kind, orientation, the
deliberate skeleton error, and the occluder gap (how far the nearest reading of the crop window lies
in front of the true hand joint: > 0.2 m means something other than the hand is nearest).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from teleopd.config import HandConfig
from teleopd.hand.classifier import HandClassifier
from teleopd_train.hand import dataset

FACTORS = {  # name -> (dataset field, bin edges)
    "hand depth (m)": ("hand_depth_m", [1.5, 2.0, 2.5, 3.0, 3.5]),
    "visible hand pixels": ("visible_px", [100, 200, 400, 800]),
    "fingers-to-sensor angle (deg)": ("fingers_view_deg", [30, 60, 90, 120, 150]),
    "palm-to-sensor angle (deg)": ("palm_view_deg", [30, 60, 90, 120]),
    "occluder gap (m)": ("occluder_gap_m", [0.05, 0.1, 0.15, 0.2, 0.3]),
}
CATEGORIES = {"kind": "kind_names", "orientation": "orientation_names"}


def occluder_gap(data: dict[str, np.ndarray]) -> np.ndarray:
    """True hand depth minus the nearest reading in the paper's 2L window around the skeleton joint."""
    gap = np.full(len(data["label"]), np.nan, np.float32)
    for i, win in enumerate(data["crops"]):  # stored windows are centred on the skeleton joint
        c = win.shape[0] // 2
        r = max(1, int(round(float(data["K"]) / float(data["hand_depth_m"][i]) * float(data["scale"][i]))))
        valid = win[max(0, c - r): c + r, max(0, c - r): c + r]
        valid = valid[valid > 0]
        if valid.size:
            gap[i] = data["true_depth_m"][i] - valid.min() / 1000.0
    return gap


def table(name: str, values: np.ndarray, correct: np.ndarray, edges: list[float] | None = None,
          names: list[str] | None = None) -> list[str]:
    """Markdown rows: bin, crops, accuracy, share of all errors."""
    idx = np.digitize(values, edges) if edges is not None else values.astype(int)
    errors = max(1, int((~correct).sum()))
    rows = [f"| {name} | crops | accuracy | share of errors |", "|---|---|---|---|"]
    for b in np.unique(idx):
        s = idx == b
        if edges is not None:
            lo = "" if b == 0 else f"{edges[b - 1]:g}"
            hi = "" if b == len(edges) else f"{edges[b]:g}"
            label = f"< {hi}" if not lo else f">= {lo}" if not hi else f"{lo}–{hi}"
        else:
            label = names[b] if names else str(b)
        rows.append(f"| {label} | {int(s.sum())} | {correct[s].mean():.2%} | {(~correct[s]).sum() / errors:.1%} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="a tools/make_hand_dataset.py file; its test split is used")
    ap.add_argument("--model", default="", help=".safetensors (default: the shipped model)")
    ap.add_argument("--split", choices=("test", "train"), default="test",
                    help="the people scored: the held-out test split, or the train split (how well the model fits)")
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    clf = HandClassifier.load(args.model or None)
    cfg = dataclasses.replace(HandConfig(), representation=clf.representation, orient=clf.orient,
                              **clf.preprocessing)
    data = dataset.load(args.data, cfg, progress=True)
    test = (data["split"] == (1 if args.split == "test" else 0)) & data["ok"]
    data["occluder_gap_m"] = occluder_gap(data)
    correct = (clf.predict_batch(data["image"][test]) >= 0.5) == data["label"][test]
    lines = [f"{args.data}: {int(test.sum())} {args.split}-split crops, accuracy {correct.mean():.2%} "
             f"({clf.config.label()}, {clf.representation}, {clf.preprocessing})", ""]
    for name, (field, edges) in FACTORS.items():
        lines += table(name, data[field][test], correct, edges) + [""]
    for name, names in CATEGORIES.items():
        lines += table(name, data[name][test], correct, names=[str(n) for n in data[names]]) + [""]
    lines += table("skeleton error", data["hand_error"][test], correct, names=["no", "yes (3-8 cm)"])
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps({"accuracy": float(correct.mean()), "crops": int(test.sum())}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

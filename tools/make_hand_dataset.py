"""Open/closed hand depth crops from the synthetic Kinect, split by subject (cross-person).

    .venv/bin/python tools/make_hand_dataset.py --out data/hand.npz            # 20 subjects × 8000 (paper scale)
    .venv/bin/python tools/make_hand_dataset.py --subjects 20 --per-subject 1000 --out data/hand20k.npz
    .venv/bin/python tools/make_hand_dataset.py --small --out /tmp/hand_small.npz  # 4 × 40, for tests
    .venv/bin/python tools/make_hand_dataset.py --variety --renderer ellipsoid --sensor-profile realsense_d435 ...

Each sample is one full 640×480 synthetic frame (only the window below is rendered), with the
skeleton's right-hand joint drawn from the tracker error model (jitter, 10% hand-joint errors), so
the window is centred where the real pipeline would centre it, not on the true hand.

The format of the file: `teleopd_train/hand/synthetic.py`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from teleopd.sim.alloc import tune_allocator
from teleopd.sim.hand import HAND_MODELS
from teleopd.sim.profiles import PROFILES, profile
from teleopd.sim.sampling import ORIENTATIONS
from teleopd_train.hand.synthetic import HALF_M, KINDS, generate


def contact_sheet(
    data: dict[str, np.ndarray], path: str | Path, per_row: int = 12, threshold_mm: float = 150.0
) -> None:
    """PNG: per pose kind, a row of raw crops (depth relative to the nearest reading) over their
    binarization at D_min + T inside the central 2L window (red box), as the hand stage sees them."""
    crops, kinds = data["crops"], data["kind"]
    fx = json.loads(str(data["sensor"]))["fx"]
    side = crops.shape[1]
    rows = []
    for k, name in enumerate(KINDS):
        tiles = []
        for i in np.flatnonzero(kinds == k)[:per_row]:
            c = crops[i].astype(np.float32)
            scale = float(data["scale"][i])
            cu, cv = (data["hand_uv"][i] - data["origin"][i]) * scale
            L = fx * HALF_M / float(data["hand_depth_m"][i]) * scale
            x0, y0, x1, y1 = (int(round(cu - L)), int(round(cv - L)), int(round(cu + L)), int(round(cv + L)))
            win = c[max(0, y0):y1, max(0, x0):x1]
            dmin = win[win > 0].min() if (win > 0).any() else 0.0
            raw = np.where(c > 0, 255 - (c - dmin) / 500 * 255, 0).clip(0, 255).astype(np.uint8)
            b = np.zeros_like(raw)
            sub = b[max(0, y0):y1, max(0, x0):x1]
            sub[(win > 0) & (win <= dmin + threshold_mm)] = 255
            t = cv2.cvtColor(np.vstack([raw, b]), cv2.COLOR_GRAY2BGR)
            cv2.rectangle(t, (x0, y0), (x1, y1), (0, 0, 255), 1)
            cv2.putText(t, f"{data['hand_depth_m'][i]:.1f}m {ORIENTATIONS[data['orientation'][i]][:6]}",
                        (2, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 255, 255), 1)
            tiles.append(t)
        tiles += [np.zeros((2 * side, side, 3), np.uint8)] * (per_row - len(tiles))
        row = np.hstack(tiles)
        label = "closed" if name in ("fist", "thumb_straight") else "open" if name == "open" else "open/closed"
        cv2.putText(row, f"{name} ({label})", (2, 2 * side - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 0), 1)
        rows.append(row)
    cv2.imwrite(str(path), np.vstack(rows))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subjects", type=int, default=20)
    ap.add_argument("--per-subject", type=int, default=8000)
    ap.add_argument("--test-subjects", type=int, default=None, help="held-out subjects (default: 20%%)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=96, help="stored crop side (px)")
    ap.add_argument("--small", action="store_true", help="4 subjects × 40 (tests)")
    ap.add_argument("--sensor-profile", default="kinect_v1", choices=list(PROFILES))
    ap.add_argument("--variety", action="store_true",
                    help="hand geometry families, gloves, sleeves, watches, held objects, hands near the body")
    ap.add_argument(
        "--renderer", default="capsule", choices=HAND_MODELS, help="hand model (needs --variety unless capsule)"
    )
    ap.add_argument("--out", default="data/hand.npz")
    ap.add_argument("--sheet", help="also write a contact-sheet PNG here")
    args = ap.parse_args(argv)
    if args.small:
        args.subjects, args.per_subject = 4, 40
    tune_allocator()
    t0 = time.perf_counter()
    data = generate(args.subjects, args.per_subject, args.seed, args.size, args.test_subjects,
                    profile(args.sensor_profile), variety=args.variety, renderer=args.renderer)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".partial.npz")
    np.savez_compressed(tmp, **data)
    os.replace(tmp, out)  # atomic: a reader never sees a half-written file
    if args.sheet:
        contact_sheet(data, args.sheet)
    n = len(data["label"])
    print(f"wrote {out}: {n} samples, {int((data['split'] == 1).sum())} test "
          f"(subjects {sorted(set(data['subject'][data['split'] == 1].tolist()))}), "
          f"{time.perf_counter() - t0:.1f} s, {out.stat().st_size / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

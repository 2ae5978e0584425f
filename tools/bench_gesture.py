"""Benchmark gesture recognition cost on this CPU: per-frame motion update and per-window classification.

    .venv/bin/python tools/bench_gesture.py [--windows 300] [--threads 1]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

from teleopd.config import GestureConfig
from teleopd.gesture import model as gm
from teleopd.gesture.motion import Intrinsics
from teleopd.gesture.recognizer import GestureRecognizer


def stats(samples: list[float]) -> str:
    a = np.asarray(samples) * 1e3
    return f"median {np.median(a):.2f} ms, p95 {np.percentile(a, 95):.2f} ms, mean {a.mean():.2f} ± {a.std():.2f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--model", default="")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = GestureConfig(model=args.model)
    rec = GestureRecognizer(gm.load(args.model), cfg)
    k = Intrinsics(580.0, 580.0, 319.5, 239.5)
    rng = np.random.default_rng(0)
    joints = {"hip_center": [0.0, 0.1, 2.5], "spine": [0.0, 0.0, 2.5], "shoulder_center": [0.0, -0.35, 2.5],
              "head": [0.0, -0.55, 2.5]}
    frames = [rng.integers(1500, 3500, (480, 640), dtype=np.uint16) for _ in range(8)]
    push, window = [], []
    for i in range(cfg.window_frames + 10):  # fill the window
        rec.imager.push(frames[i % len(frames)], k, joints)
    for i in range(args.windows):
        t0 = time.perf_counter()
        rec.imager.push(frames[i % len(frames)], k, joints)
        t1 = time.perf_counter()
        rec.classify()  # motion image (eq. 1 over the window) + Sobel + MCCNN forward
        t2 = time.perf_counter()
        push.append(t1 - t0)
        window.append(t2 - t1)
    print(f"CPU: {platform.processor() or platform.machine()}, torch threads {args.threads}, "
          f"window {cfg.window_frames} frames, 640×480 depth")
    print(f"per frame (body crop + difference): {stats(push)}")
    print(f"per window (motion image + MCCNN):  {stats(window)}")


if __name__ == "__main__":
    main()

"""Benchmark gesture recognition cost on this CPU: per-frame motion update and per-window classification.

    .venv/bin/python tools/bench_gesture.py [--windows 300] [--runtime onnxruntime|opencv]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from teleopd.config import GestureConfig
from teleopd.gesture import network
from teleopd.gesture.motion import Intrinsics
from teleopd.gesture.recognizer import GestureRecognizer


def stats(samples: list[float]) -> str:
    a = np.asarray(samples) * 1e3
    return f"{np.median(a):.2f} | {np.percentile(a, 95):.2f} | {a.mean():.2f} ± {a.std():.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", type=int, default=300)
    ap.add_argument("--runtime", default="", help="onnxruntime or opencv (default: onnxruntime when installed)")
    ap.add_argument("--model", default="")
    args = ap.parse_args()
    cfg = GestureConfig(model=args.model)
    rec = GestureRecognizer(network.load(args.model, args.runtime), cfg)
    k = Intrinsics(580.0, 580.0, 319.5, 239.5)
    rng = np.random.default_rng(0)
    joints = {"hip_center": [0.0, 0.1, 2.5], "spine": [0.0, 0.0, 2.5], "shoulder_center": [0.0, -0.35, 2.5],
              "head": [0.0, -0.55, 2.5]}
    frames = [rng.integers(1500, 3500, (480, 640), dtype=np.uint16) for _ in range(8)]
    push, window = [], []
    for i in range(cfg.window_frames + 10):  # fill the window
        rec.imager.push(frames[i % len(frames)], k, joints)
    push_cpu, window_cpu = [], []
    load0 = os.getloadavg()
    for i in range(args.windows):
        t0, c0 = time.perf_counter(), time.thread_time()
        rec.imager.push(frames[i % len(frames)], k, joints)
        t1, c1 = time.perf_counter(), time.thread_time()
        rec.classify()  # motion image (eq. 1 over the window) + Sobel + MCCNN forward
        t2, c2 = time.perf_counter(), time.thread_time()
        push.append(t1 - t0)
        window.append(t2 - t1)
        push_cpu.append(c1 - c0)
        window_cpu.append(c2 - c1)
    load1 = os.getloadavg()
    runtime = rec.model.net.runtime
    print(f"Command: `.venv/bin/python tools/bench_gesture.py --windows {args.windows} --runtime {runtime}`")
    print(f"CPU: {platform.processor() or platform.machine()} ({os.cpu_count()} cores, shared with other jobs), "
          f"ONNX graph on {rec.model.net.runtime}, 1 thread; load average {load0[0]:.2f} at start, "
          f"{load1[0]:.2f} at the end; window t = {cfg.window_frames} frames, 640×480 depth input")
    print()
    print("| step | clock | median ms | p95 ms | mean ± std ms |")
    print("|---|---|---|---|---|")
    print(f"| per used frame: body crop + difference | wall | {stats(push)} |")
    print(f"| per used frame: body crop + difference | thread CPU | {stats(push_cpu)} |")
    print(f"| per window: motion image (eq. 1) + Sobel + MCCNN | wall | {stats(window)} |")
    print(f"| per window: motion image (eq. 1) + Sobel + MCCNN | thread CPU | {stats(window_cpu)} |")


if __name__ == "__main__":
    main()

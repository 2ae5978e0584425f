"""Benchmark: the shipped CNNs on each inference runtime against torch, interleaved in one run, one thread each.

Per hand crop and per gesture window, at batch 1 and batch 8 (the recognition worker batches across bindings):
torch (the training framework: the safetensors weights in HandNet / MCCNN, eager), onnxruntime and OpenCV's
DNN module (both on the exported ONNX graphs). Medians of wall time; ratios against torch in the same run.

    .venv/bin/python tools/bench_runtimes.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from teleopd.gesture import model as gm
from teleopd.gesture import network
from teleopd.hand import model as hand_model
from teleopd.hand.classifier import HandClassifier
from teleopd.onnxnet import RUNTIMES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200, help="timed calls per case (batch 8: a quarter)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    import cv2

    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    crops = (rng.random((8, 50, 50)) > 0.5).astype(np.float32)
    windows = (rng.random((8, 100, 100)) * 255).astype(np.uint8)
    hand_torch, gesture_torch = hand_model.load(), gm.load()

    def torch_hand(x):
        with torch.inference_mode():
            return torch.softmax(hand_torch(torch.from_numpy(x)[:, None]), 1)[:, 1].numpy()

    cases = {("hand crop", "torch"): torch_hand,
             ("gesture window", "torch"): lambda x: gm.predict_proba(gesture_torch, x)}
    for rt in RUNTIMES:
        cases[("hand crop", rt)] = HandClassifier.load(runtime=rt).predict_batch
        cases[("gesture window", rt)] = network.load(runtime=rt).classify_batch
    inputs = {"hand crop": crops, "gesture window": windows}
    times: dict[tuple[str, str, int], list[float]] = {}
    load0 = os.getloadavg()
    for rep in range(args.repeats):
        for (what, rt), fn in cases.items():
            for batch in (1, 8):
                if batch == 8 and rep % 4:
                    continue
                x = inputs[what][:batch]
                x = list(x) if what == "gesture window" and rt != "torch" else x
                t0 = time.perf_counter()
                fn(x)
                times.setdefault((what, rt, batch), []).append(time.perf_counter() - t0)
    load1 = os.getloadavg()
    print(f"Command: `.venv/bin/python tools/bench_runtimes.py --repeats {args.repeats}` — torch {torch.__version__}, "
          f"OpenCV {cv2.__version__}, onnxruntime {_ort_version()}; one thread each; load average {load0[0]:.1f} at "
          f"start, {load1[0]:.1f} at the end ({os.cpu_count()} cores, shared). Medians, first call excluded.")
    print()
    print("| input | batch | torch ms | onnxruntime ms | ratio | OpenCV DNN ms | ratio |")
    print("|---|---|---|---|---|---|---|")
    for what in inputs:
        for batch in (1, 8):
            med = {rt: 1e3 * float(np.median(times[(what, rt, batch)][1:])) for rt in ("torch", *RUNTIMES)}
            print(f"| {what} | {batch} | {med['torch']:.2f} | {med['onnxruntime']:.2f} | "
                  f"{med['onnxruntime'] / med['torch']:.2f} | {med['opencv']:.2f} | "
                  f"{med['opencv'] / med['torch']:.2f} |")


def _ort_version() -> str:
    import onnxruntime

    return onnxruntime.__version__


if __name__ == "__main__":
    main()

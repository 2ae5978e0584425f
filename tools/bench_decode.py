"""Benchmark: decode + validate + pair of a 640x480 DepthFrame and a SkeletonFrame (target: p50 <= 0.3 ms).

Baseline in the same run: bare msgpack.unpackb of the same two payloads (no validation), so the ratio
shows what validation and pairing cost on top of parsing.

    .venv/bin/python tools/bench_decode.py [--repeats 2000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import msgpack
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from teleopd import messages  # noqa: E402
from teleopd.pairing import Pairer  # noqa: E402
from tests.frames import INTRINSICS, STANDING  # noqa: E402


def measure(fn, repeats: int) -> np.ndarray:
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter_ns()
        fn(i)
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    depth = rng.integers(800, 4000, size=(480, 640), dtype=np.uint16)
    depth_payload = messages.encode(messages.depth_frame("kinect0", 7, 1_000, depth, INTRINSICS))
    skel_payload = messages.encode(messages.skeleton_frame("kinect0", 7, 1_000, {1: STANDING}))
    pairer = Pairer(tolerance_ns=20_000_000)

    def ours(_):
        d = messages.decode(depth_payload, expect="teleop.DepthFrame")
        s = messages.decode(skel_payload, expect="teleop.SkeletonFrame")
        pairer.add_depth(d)
        assert pairer.match(s) is d

    def bare(_):
        msgpack.unpackb(depth_payload)
        msgpack.unpackb(skel_payload)

    measure(ours, 200), measure(bare, 200)  # warm up
    # Interleave rounds so machine noise hits both alike.
    ours_t, bare_t = [], []
    for _ in range(5):
        ours_t.append(measure(ours, args.repeats // 5))
        bare_t.append(measure(bare, args.repeats // 5))
    ours_t, bare_t = np.concatenate(ours_t), np.concatenate(bare_t)
    result = {
        "decode_validate_pair_p50_us": float(np.median(ours_t)),
        "decode_validate_pair_p99_us": float(np.percentile(ours_t, 99)),
        "bare_msgpack_p50_us": float(np.median(bare_t)),
        "ratio_p50": float(np.median(ours_t) / np.median(bare_t)),
    }
    print(f"decode+validate+pair 640x480 depth + skeleton: p50 {result['decode_validate_pair_p50_us']:.1f} us, "
          f"p99 {result['decode_validate_pair_p99_us']:.1f} us; bare msgpack p50 {result['bare_msgpack_p50_us']:.1f} us; "
          f"ratio {result['ratio_p50']:.2f}x  (target p50 <= 300 us)")
    return result


if __name__ == "__main__":
    main()

"""Benchmark the hand stage's per-frame cost on this CPU: crop + shipped CNN (classify_hand).

    .venv/bin/python tools/bench_hand.py [--frames 2000] [--runtime onnxruntime|opencv] [--model PATH]
        [--compare PATH ...]

Frames are rendered by teleopd.sim (pick_and_place, seed 0), so the crop sees real geometry. The
baseline, timed in the same loop, is the paper's crop (D_min over the whole window: occluder margin
and surface step off); the crop rotated to the forearm (hand.orient = forearm) and the unrotated one
are timed in the same loop too. Each --compare model ("" = the shipped one) is timed in the same loop, so
two models are compared under the same machine load.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numpy as np

from teleopd.config import HandConfig
from teleopd.hand.classifier import HandClassifier, classify_hand
from teleopd.hand.crop import crop_hand


def stats(samples: list[float]) -> str:
    a = np.asarray(samples) * 1e3
    return f"median {np.median(a):.3f} ms, p95 {np.percentile(a, 95):.3f} ms, mean {a.mean():.3f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runtime", default="", help="onnxruntime or opencv (default: onnxruntime when installed)")
    ap.add_argument("--model", default="")
    ap.add_argument("--compare", action="append", default=[],
                    help="another model to time in the same loop (repeatable; \"\" = the shipped one)")
    args = ap.parse_args()
    from teleopd.sim import Sensor
    from teleopd.sim.scenarios import play

    clf = HandClassifier.load(args.model or None, runtime=args.runtime)
    cfg = dataclasses.replace(HandConfig(), representation=clf.representation, orient=clf.orient,
                              **clf.preprocessing)
    paper = dataclasses.replace(cfg, occluder_margin_mm=0.0, surface_step_mm=0.0, orient="none")
    oriented = {o: dataclasses.replace(cfg, orient=o) for o in ("none", "forearm")}
    others = []  # (label, classifier, its crop config, crop + CNN times, CNN times)
    for path in args.compare:
        o = HandClassifier.load(path or None, runtime=args.runtime)
        o_cfg = dataclasses.replace(HandConfig(), representation=o.representation, orient=o.orient,
                                    **o.preprocessing)
        others.append((f"{o.config.label()} ({path or 'shipped'})", o, o_cfg, [], []))
    intr = Sensor().intrinsics
    scenes = []
    for i, (frame, gt, _) in enumerate(play("pick_and_place", seed=0)):
        body = next((b for b in frame.bodies if b["body_id"] == gt["body_id"]), None)
        if body and i % 10 == 0:
            scenes.append((frame.depth, body["joints"]["hand_right"], body["joints"]["elbow_right"]))
    full, full_cpu, crop_t, cnn_t, paper_t = [], [], [], [], []
    orient_t = {o: [] for o in oriented}
    load0 = os.getloadavg()
    for k in range(args.frames + 100):
        depth, joint, elbow = scenes[k % len(scenes)]
        c0 = time.thread_time()
        t0 = time.perf_counter()
        crop, p = classify_hand(clf, depth, intr, joint, cfg, elbow)
        t1 = time.perf_counter()
        c1 = time.thread_time()
        c1b = time.thread_time()
        c = crop_hand(depth, intr, joint, cfg, elbow)
        c2 = time.thread_time()
        if c.ok:
            clf.predict(c.image)
        c3 = time.thread_time()
        crop_hand(depth, intr, joint, paper)
        c4 = time.thread_time()
        for o, o_cfg in oriented.items():
            e0 = time.thread_time()
            crop_hand(depth, intr, joint, o_cfg, elbow)
            if k >= 100:
                orient_t[o].append(time.thread_time() - e0)
        for _, o, o_cfg, o_full, o_cnn in others:
            d0 = time.thread_time()
            oc, _ = classify_hand(o, depth, intr, joint, o_cfg, elbow)
            d1 = time.thread_time()
            if oc.ok:
                o.predict(oc.image)
            d2 = time.thread_time()
            if k >= 100:
                o_full.append(d1 - d0)
                if oc.ok:
                    o_cnn.append(d2 - d1)
        if k >= 100:  # warm-up
            full.append(t1 - t0)
            full_cpu.append(c1 - c0)
            crop_t.append(c2 - c1b)
            paper_t.append(c4 - c3)
            if c.ok:
                cnn_t.append(c3 - c2)
    print(f"CPU: {platform.processor() or platform.machine()}, ONNX graph on {clf.net.runtime}, "
          f"model {clf.config.label()} ({clf.representation}, orient {clf.orient}), "
          f"{len(scenes)} distinct 640×480 frames")
    print(f"load average {load0[0]:.2f} at start, {os.getloadavg()[0]:.2f} at the end "
          f"({os.cpu_count()} cores, shared with other jobs)")
    print(f"crop + CNN (classify_hand), wall: {stats(full)}")
    print(f"crop + CNN (classify_hand), thread CPU time: {stats(full_cpu)}")
    print(f"crop only, thread CPU time: {stats(crop_t)}")
    print(f"baseline: paper's crop (occluder measures off), thread CPU time: {stats(paper_t)}; "
          f"crop / baseline median ratio {np.median(crop_t) / np.median(paper_t):.2f}")
    print(f"CNN only (predict), thread CPU time: {stats(cnn_t)}")
    print(f"crop, orient none, thread CPU time: {stats(orient_t['none'])}")
    print(f"crop, orient forearm, thread CPU time: {stats(orient_t['forearm'])}; forearm / none median ratio "
          f"{np.median(orient_t['forearm']) / np.median(orient_t['none']):.2f}, added "
          f"{1e3 * (np.median(orient_t['forearm']) - np.median(orient_t['none'])):.3f} ms")
    for label, _, _, o_full, o_cnn in others:
        print(f"compared, same loop: {label}: crop + CNN thread CPU time: {stats(o_full)}; "
              f"CNN only: {stats(o_cnn)}")


if __name__ == "__main__":
    main()

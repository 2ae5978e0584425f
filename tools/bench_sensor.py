"""Sensor-host CPU time per frame for each device path, and the pose model's landmark error on the photograph.

Each path plays a recording its SDK wrote (pick_and_place seed 11 rendered by the simulator) through
the host's own code: SDK read (+ registration), MediaPipe pose, lifting, message encoding. CPU time
is the process's (all threads: librealsense, libk4a and MediaPipe run their own). The baseline, in
the same run: the simulator's own host rendering one frame (`teleopd sim`).

    nice -n 10 .venv/bin/python tools/bench_sensor.py --frames 60 --json docs/results/sensor_bench.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from teleopd import messages
from teleopd.sensorhost import kinect1, recordings
from teleopd.sensorhost.cli import open_source
from teleopd.sensorhost.host import Skeletonizer, skeleton_message
from teleopd.sensorhost.pose import ColorPose
from teleopd.sim.scenarios import play
from teleopd.sim.sensor import Sensor

SENSOR = dataclasses.replace(Sensor(), fx=kinect1.INTRINSICS["fx"], fy=kinect1.INTRINSICS["fy"])
PHOTO_MARKS = {"nose": ((0,), (224, 128)), "right_shoulder": ((12,), (105, 245)),
               "left_shoulder": ((11,), (325, 250)), "right_hand": ((16, 18, 20), (160, 490))}


def bench_path(kind: str, recording: Path) -> dict:
    """Median CPU ms per frame by stage of one device path."""
    source = open_source(kind, None, str(recording), None)
    skel = Skeletonizer(ColorPose(video=True))
    stages = {"read": [], "pose+lift": [], "encode": [], "total": []}
    try:
        while True:
            t0 = time.process_time()
            cap = source.read()
            t1 = time.process_time()
            if cap is None:
                break
            bodies = skel.bodies(cap)
            t2 = time.process_time()
            messages.encode(messages.depth_frame("b", cap.frame_number, 0, cap.depth, cap.depth_intrinsics))
            messages.encode(skeleton_message("b", cap.frame_number, 0, bodies))
            t3 = time.process_time()
            for name, dt in (("read", t1 - t0), ("pose+lift", t2 - t1), ("encode", t3 - t2), ("total", t3 - t0)):
                stages[name].append(dt * 1e3)
    finally:
        source.close()
        skel.close()
    return {name: round(statistics.median(v), 1) for name, v in stages.items()} | {"frames": len(stages["total"])}


def bench_sim(frames: int) -> float:
    """Median CPU ms the simulator's host spends rendering one frame (the baseline)."""
    out, it = [], play("pick_and_place", 11, SENSOR, 15.0)
    for _ in range(frames):
        t0 = time.process_time()
        next(it)
        out.append((time.process_time() - t0) * 1e3)
    return round(statistics.median(out), 1)


def photo_error() -> dict:
    """Pixel distance of each checked landmark from the point marked by eye on the astronaut photograph."""
    from skimage import data

    pose = ColorPose(video=False)
    lm = pose.landmarks(data.astronaut())
    pose.close()
    return {name: round(float(np.hypot(*(lm.xy[list(idx)].mean(axis=0) - mark))), 1)
            for name, (idx, mark) in PHOTO_MARKS.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    caps = list(recordings.sim_captures("pick_and_place", 11, SENSOR, frames=args.frames, fps=15))
    results = {"machine": f"{platform.machine()}, {platform.processor() or platform.node()}, "
                          f"Python {platform.python_version()}", "frames": args.frames}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        paths = {"realsense": tmp / "r.db3", "k4a": tmp / "k.mkv", "freenect": tmp / "fakenect"}
        recordings.write_realsense(paths["realsense"], caps, SENSOR, fps=15)
        recordings.write_k4a(paths["k4a"], caps, SENSOR, fps=15)
        recordings.write_fakenect(paths["freenect"], caps, fps=15)
        results["baseline_sim_render_ms"] = bench_sim(args.frames)
        for kind, path in paths.items():
            r = bench_path(kind, path)
            r["ratio_to_sim_render"] = round(r["total"] / results["baseline_sim_render_ms"], 2)
            results[kind] = r
            print(kind, r, flush=True)
    results["photo_landmark_error_px"] = photo_error()
    print(json.dumps(results, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()

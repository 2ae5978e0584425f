"""Recorder and dashboard costs on simulated Kinect frames: MCAP write/read throughput and compression per
codec, and the dashboard's per-sample work in Zenoh's thread (decode + view + JSON).

    .venv/bin/python tools/bench_recording.py [--frames 240] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from teleopd import messages, recording
from teleopd.dashboard.server import Target, Views


def sim_frames(n: int, distinct: int = 8) -> list[tuple[str, bytes, str]]:
    """n depth+skeleton pairs at 30 fps from the simulator (`distinct` rendered frames, cycled)."""
    from teleopd.sim.body import Pose, Subject
    from teleopd.sim.scene import Person, Scene, render_frame
    from teleopd.sim.sensor import Sensor

    sensor = Sensor()
    rendered = []
    for i in range(distinct):
        scene = Scene(people=[Person(Subject(), Pose(x=0.05 * i, z=2.2 + 0.05 * i))])
        rendered.append(render_frame(scene, sensor, np.random.default_rng(i)).depth)
    joints = {name: [0.01 * k, -0.02 * k, 2.0] for k, name in enumerate(messages.JOINT_NAMES)}
    out = []
    t0 = time.time_ns()
    for seq in range(1, n + 1):
        stamp = t0 + seq * 33_333_333
        d = messages.depth_frame("kinect0", seq, stamp, rendered[seq % distinct], sensor.intrinsics)
        s = messages.skeleton_frame("kinect0", seq, stamp, {1: joints})
        out.append(("teleop/sensor/kinect0/depth", messages.encode(d), messages.encoding("teleop.DepthFrame")))
        out.append(("teleop/sensor/kinect0/skeleton", messages.encode(s), messages.encoding("teleop.SkeletonFrame")))
    return out


def pct(values: list[float]) -> str:
    p50, p99 = np.percentile(values, [50, 99])
    return f"{p50:.0f} / {p99:.0f}"


def bench_recorder(samples, folder: Path) -> list[str]:
    payload = sum(len(p) for _, p, _ in samples)
    rows = ["| codec | file MB | ratio | write MB/s | per-message write p50 / p99 (µs) | read MB/s |",
            "|---|---|---|---|---|---|"]
    for codec in ("zstd", "lz4", "none"):
        path = folder / f"bench_{codec}.mcap"
        per_msg = []
        t0 = time.perf_counter()
        with open(path, "wb") as f:
            rec = recording.Recorder(f, compression=codec)
            t_base = time.time_ns()
            for i, (key, data, enc) in enumerate(samples):
                t = time.perf_counter()
                rec.offer(key, data, enc, t_base + i * 16_666_666)
                rec.write_pending(timeout_s=0)
                per_msg.append((time.perf_counter() - t) * 1e6)
            rec.close()
        wall = time.perf_counter() - t0
        size = path.stat().st_size
        t0 = time.perf_counter()
        n = sum(1 for _ in recording.iter_messages(path))
        read = time.perf_counter() - t0
        assert n == len(samples)
        rows.append(f"| {codec} | {size / 1e6:.1f} | {payload / size:.1f}x | {payload / 1e6 / wall:.0f} | "
                    f"{pct(per_msg)} | {payload / 1e6 / read:.0f} |")
    return rows


def bench_dashboard(samples) -> list[str]:
    views = Views(Target(depth_fps=1e9))  # no throttling: every frame converted
    cost = {"depth": [], "skeleton": []}
    sizes = {"depth": [], "skeleton": []}
    for key, data, _ in samples:
        kind = key.rsplit("/", 1)[1]
        t = time.perf_counter()
        msg = messages.decode(data)
        body = views.depth(msg) if kind == "depth" else views.skeleton(msg)
        text = json.dumps({"kind": kind, **body})
        cost[kind].append((time.perf_counter() - t) * 1e6)
        sizes[kind].append(len(text))
    return ["| sample | decode + view + JSON p50 / p99 (µs) | JSON to the browser (kB) |", "|---|---|---|",
            *(f"| {k} | {pct(v)} | {np.mean(sizes[k]) / 1e3:.1f} |" for k, v in cost.items())]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=240, help="depth+skeleton pairs (30 fps)")
    parser.add_argument("--markdown", help="write the section body here instead of stdout")
    args = parser.parse_args()
    samples = sim_frames(args.frames)
    payload = sum(len(p) for _, p, _ in samples)
    with tempfile.TemporaryDirectory() as tmp:
        rec_rows = bench_recorder(samples, Path(tmp))
    dash_rows = bench_dashboard(samples)
    text = "\n".join([
        f"`tools/bench_recording.py --frames {args.frames}`: {len(samples)} messages "
        f"({args.frames} simulated 640×480 depth frames + skeletons, {payload / 1e6:.0f} MB of payload), "
        "in-process (no Zenoh), one core.", "",
        "MCAP recorder (`teleopd record`'s writer: 256 KiB chunks, flushed at least every 0.5 s), then a full "
        "read back with `recording.iter_messages`:", "", *rec_rows, "",
        "Dashboard work per Zenoh sample, in Zenoh's thread (depth preview 160×120 mono8, base64):", "",
        *dash_rows, ""])
    if args.markdown:
        Path(args.markdown).write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

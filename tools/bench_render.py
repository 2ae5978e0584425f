"""Benchmark: one 640×480 synthetic Kinect frame (body, hands, scene, noise, skeleton) on one core.

    .venv/bin/python tools/bench_render.py [--frames 200] [--seed 0]

Cases: 'full' renders everything (floor, walls, clutter, people) each frame; 'cached' reuses the
static background render, as the scenario publisher does (the scene does not move); 'two_people'
is 'cached' with a second person. Prints p50/p90/max per case (ms, process CPU time per frame).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from teleopd.sim import Background, Person, Scene, Sensor, SkeletonModel, Subject, render_frame
from teleopd.sim.alloc import tune_allocator
from teleopd.sim.sampling import random_pose, sample_hand_scene


def scenes(rng: np.random.Generator, n: int, two: bool) -> list[Scene]:
    out = []
    for i in range(n):
        scene, _ = sample_hand_scene(rng, Subject.sample(rng, i), bool(i % 2))
        scene.people = scene.people[:1]
        if two:
            other = Subject.sample(rng, -1)
            p = scene.people[0].pose
            scene.people.append(Person(other, random_pose(rng, other, p.x + 1.0, p.z + 0.3, 0.3)))
        out.append(scene)
    return out


def bench(name: str, rng: np.random.Generator, sensor: Sensor, frames: int, cached: bool, two: bool) -> None:
    times = []
    skel = SkeletonModel(rng)
    for scene in scenes(rng, frames, two):
        bg = None
        if cached:
            bg = Background.of(scene.with_people([]), sensor)
        t = time.process_time()
        render_frame(scene, sensor, rng, skel, background=bg)
        times.append((time.process_time() - t) * 1e3)
    t = np.array(times)
    print(f"{name:11s} p50 {np.percentile(t, 50):6.2f} ms   p90 {np.percentile(t, 90):6.2f} ms   "
          f"max {t.max():6.2f} ms   ({len(t)} frames)")


def noise_table(seed: int = 0) -> None:
    """Measured axial noise of a flat wall (std of error over 4 × 320×240 px) against the model."""
    from teleopd.sim.noise import apply_noise

    s = replace(Sensor(), edge_dropout_p=0.0, hole_p=0.0)
    rng = np.random.default_rng(seed)
    print("z (m)   model sigma (mm)   measured std (mm)   ratio   quantum (mm)")
    for z in (0.9, 1.5, 2.0, 2.5, 3.0, 3.5, 3.9):
        err = np.concatenate([(m[m > 0].astype(float) - 1000 * z)
                              for m in (apply_noise(np.full((240, 320), z, np.float32), s, rng) for _ in range(4))])
        model = 1000 * s.sigma_z(z)
        print(
            f"{z:5.2f}   {model:16.2f}   {err.std():17.2f}   {err.std() / model:5.2f}   {1000 * s.quantum_m(z):11.2f}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    tune_allocator()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?") \
        if Path("/proc/cpuinfo").exists() else platform.processor()
    print(f"{cpu}; Python {platform.python_version()}, numpy {np.__version__}")
    sensor = Sensor()
    rng = np.random.default_rng(args.seed)
    render_frame(scenes(rng, 1, False)[0], sensor, rng)  # warm caches (rays, noise bank)
    bench("full", rng, sensor, args.frames, cached=False, two=False)
    bench("cached", rng, sensor, args.frames, cached=True, two=False)
    bench("two_people", rng, sensor, args.frames, cached=True, two=True)
    noise_table(args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())

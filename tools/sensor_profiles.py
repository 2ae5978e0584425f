"""Sensor profiles side by side: one scene at every profile (PNG) and each model's measured noise.

    .venv/bin/python tools/sensor_profiles.py --png docs/results/sim_sensor_profiles.png

Prints, per profile and distance, the model's σz and the measured std on a flat wall (4 frames of
240×320 px, holes and edge effects off), and the share of zero readings of the full scene.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import cv2
import numpy as np

from teleopd.sim import Person, Pose, Scene, Subject, render_frame
from teleopd.sim.body import ArmPose
from teleopd.sim.hand import HandPose
from teleopd.sim.noise import apply_noise
from teleopd.sim.profiles import PROFILES
from teleopd.sim.sampling import shoulder_positions, fit_arm
from teleopd.sim.body import FORWARD, LEFT, UP


def measured_std(sensor, z: float) -> float:
    """Std (mm) of the readings of a flat wall at z against the truth."""
    quiet = dataclasses.replace(sensor, hole_p=0.0, edge_dropout_p=0.0, speckle_frac=0.0, flying_p=0.0)
    rng = np.random.default_rng(int(100 * z))
    err = []
    for _ in range(4):
        mm = apply_noise(np.full((240, 320), z, np.float32), quiet, rng, (300, 100)).astype(float)
        err.append(mm[mm > 0] - 1000 * z)
    return float(np.concatenate(err).std())


def scene() -> Scene:
    """A person at 2.2 m reaching forward with an open right hand, a table beside them."""
    subject = Subject()
    pose = Pose(z=2.2, yaw=0.2)
    sh = shoulder_positions(subject, pose)
    rel = 0.45 * FORWARD - 0.1 * LEFT + 0.05 * UP
    arm = fit_arm(np.random.default_rng(0), subject, sh["right"], rel, FORWARD, -FORWARD, HandPose.sample(np.random.default_rng(1), "open"))
    return Scene(people=[Person(subject, Pose(z=2.2, yaw=0.2, right=arm))], back_wall_z=3.6,
                 boxes=[(np.array([0.7, -0.4, 2.0]), np.eye(3), np.array([0.4, 0.4, 0.3]))])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--png", default="")
    args = ap.parse_args(argv)
    print("| profile | z (m) | model σz (mm) | measured std (mm) |")
    print("|---|---|---|---|")
    for name, s in PROFILES.items():
        for z in (1.0, 2.0, 3.0):
            if z <= s.max_range_m:
                print(f"| {name} | {z:.1f} | {1000 * float(s.sigma_z(z)):.2f} | {measured_std(s, z):.2f} |")
    tiles = []
    for name, s in PROFILES.items():
        f = render_frame(scene(), s, np.random.default_rng(0))
        d = f.depth.astype(np.float32)
        print(f"{name}: {s.width}x{s.height}, zero readings {100 * (d == 0).mean():.1f} % of the frame")
        img = np.where(d > 0, 255 - (d - 800) / 3200 * 255, 0).clip(0, 255).astype(np.uint8)
        img = cv2.applyColorMap(img, cv2.COLORMAP_TURBO)
        img[d == 0] = 0
        img = cv2.resize(img, (int(s.width * 360 / s.height), 360))
        cv2.putText(img, f"{name} {s.width}x{s.height} f={s.fx:g}", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
        tiles.append(img)
    if args.png:
        cv2.imwrite(args.png, np.hstack(tiles))
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

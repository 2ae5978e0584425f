"""`teleopd sensor`: a real depth camera (or its recording) as a sensor host."""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
import threading

from ..bus import add_zenoh_args, apply_zenoh_args
from ..config import ZenohConfig
from .capture import DeviceLost, DeviceNotFound, RecordingError

__all__ = ["add_parser", "DEVICES", "open_source", "list_all"]

log = logging.getLogger("teleopd.sensor")

# --device kind -> (backend module, source class, what a recording of it is)
DEVICES = {
    "realsense": ("realsense", "RealSenseSource", "a rosbag2 .db3 recorded by librealsense"),
    "k4a": ("k4a", "K4ASource", "an Azure Kinect / Orbbec Femto (K4A mode) .mkv"),
    "freenect": ("kinect1", "FreenectSource", "a fakenect dump directory (INDEX.txt + frames)"),
}


def _backend(kind: str):
    return importlib.import_module(f".{DEVICES[kind][0]}", __package__)


def open_source(kind: str, serial: str | None, playback: str | None, fps: float | None):
    """Open one device or recording through its SDK."""
    backend = _backend(kind)
    return getattr(backend, DEVICES[kind][1])(serial=serial, playback=playback, fps=fps)


def list_all() -> tuple[list, list[str]]:
    """Attached devices of every kind, and why a kind could not be enumerated."""
    found, notes = [], []
    for kind in DEVICES:
        try:
            found += _backend(kind).list_devices()
        except DeviceNotFound as e:  # its SDK is not installed
            notes.append(f"{kind}: {e}")
    return found, notes


def cmd_sensor(args: argparse.Namespace) -> int:
    if args.list:
        found, notes = list_all()
        for d in found:
            print(d.line())
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        return 0
    if not args.device:
        print("teleopd sensor: --device is required (or --list)", file=sys.stderr)
        return 2
    from .host import run_host
    from .pose import POSE_MODEL, device_body_trackers

    trackers = device_body_trackers()
    log.info("sensor: device body trackers: %s; skeletons from %s on the colour stream",
             ", ".join(trackers.values()) or "none found (looked for libk4abt + pykinect-azure, NiTE2)", POSE_MODEL)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    sensor_id = args.sensor_id or f"{args.device}0"
    try:
        return run_host(lambda: open_source(args.device, args.serial, args.playback, args.fps), sensor_id,
                        apply_zenoh_args(ZenohConfig(), args), live=not args.playback, fps=args.fps, stop=stop)
    except (DeviceNotFound, DeviceLost) as e:  # nothing to run: no device at start, or it would not start
        print(f"teleopd sensor: {e}", file=sys.stderr)
        return 3
    except RecordingError as e:
        print(f"teleopd sensor: bad recording: {e}", file=sys.stderr)
        return 4


def add_parser(sub) -> None:
    """Register `teleopd sensor`."""
    kinds = "; ".join(f"{k} ({what})" for k, (_, _, what) in DEVICES.items())
    p = sub.add_parser(
        "sensor", help="sensor host for a real depth camera: realsense, k4a, freenect",
        description="Publish DepthFrame and SkeletonFrame from a depth camera (realsense: Intel RealSense D4xx; "
                    "k4a: Azure Kinect / Orbbec Femto in K4A mode; freenect: Kinect v1 via libfreenect) "
                    f"or replay its recording with --playback FILE through the same SDK. Recordings: {kinds}.")
    p.add_argument("--device", choices=list(DEVICES), help="device kind: realsense, k4a or freenect")
    p.add_argument("--list", action="store_true", help="list attached devices (an empty list when none) and exit")
    p.add_argument("--serial", help="device serial (default: the first one found)")
    p.add_argument("--playback", metavar="FILE",
                   help="replay a recording of --device through its SDK: realsense .db3, k4a .mkv, "
                        "freenect fakenect dump")
    p.add_argument("--fps", type=float,
                   help="frame rate: the live stream's, or the playback rate (default: the recording's own)")
    p.add_argument("--sensor-id", help="sensor id in the key expressions (default: <device>0)")
    add_zenoh_args(p)
    p.set_defaults(func=cmd_sensor)

"""The sensor host loop: read captures, compute skeletons, publish DepthFrame + SkeletonFrame; reconnect on loss."""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable, Protocol

from .. import keys, messages
from ..bus import Publisher, open_session
from ..config import ZenohConfig
from .capture import Capture, DeviceClock, DeviceLost, DeviceNotFound
from .lifting import BodyIds, RegisteredDepth, lift
from .pose import ColorPose

__all__ = ["Source", "Skeletonizer", "skeleton_message", "run_host"]

log = logging.getLogger("teleopd.sensor")

BACKOFF_S = (0.5, 8.0)  # first and longest wait between reconnect attempts
SUBSCRIBER_WAIT_S = 3.0


class Source(Protocol):
    """A device backend: read() -> Capture (None: end of recording), close()."""

    def read(self) -> Capture | None: ...

    def close(self) -> None: ...


class Skeletonizer:
    """Colour pose -> lifted 20-joint bodies with stable ids."""

    def __init__(self, pose: ColorPose | None = None):
        self._pose = pose or ColorPose(video=True)
        self._ids = BodyIds()

    def bodies(self, cap: Capture) -> list[dict]:
        """SkeletonFrame `bodies` entries of one capture (empty when nobody is found)."""
        lifted = None
        if cap.color is not None and cap.depth_in_color is not None:
            lm = self._pose.landmarks(cap.color)
            if lm is not None:
                lifted = lift(lm, RegisteredDepth(cap.depth_in_color, cap.color_intrinsics, cap.color_to_depth))
        body_id = self._ids.assign(lifted[0]["hip_center"] if lifted else None)
        if lifted is None:
            return []
        joints, confidence = lifted
        return [{"body_id": body_id, "joints": joints, "confidence": confidence}]

    def close(self) -> None:
        self._pose.close()


def skeleton_message(sensor_id: str, seq: int, stamp_ns: int, bodies: list[dict]) -> dict:
    """A SkeletonFrame whose bodies carry their per-joint confidence."""
    msg = messages.skeleton_frame(sensor_id, seq, stamp_ns, {b["body_id"]: b["joints"] for b in bodies})
    for out, b in zip(msg["bodies"], bodies):
        out["confidence"] = {n: float(b["confidence"][n]) for n in messages.JOINT_NAMES}
    return msg


def run_host(open_source: Callable[[], Source], sensor_id: str, zcfg: ZenohConfig, *, live: bool,
             fps: float | None, stop: threading.Event, skeletonizer: Skeletonizer | None = None) -> int:
    """Publish until stopped or the recording ends; a live device that is lost is reopened with backoff.

    fps paces publishing (a recording plays at its own device-clock rate when None).
    """
    source = open_source()  # DeviceNotFound / RecordingError surface to the caller: nothing to run
    skel = skeletonizer or Skeletonizer()
    clock = DeviceClock()
    session = open_session(zcfg)
    pub_depth = Publisher(session, keys.depth(zcfg.prefix, sensor_id), "teleop.DepthFrame")
    pub_skel = Publisher(session, keys.skeleton(zcfg.prefix, sensor_id), "teleop.SkeletonFrame")
    sent, wait, last_device_ns, due = 0, BACKOFF_S[0], None, time.monotonic()
    log.info("sensor: publishing on %s/sensor/%s/{depth,skeleton}", zcfg.prefix, sensor_id)
    if not live:  # a recording is finite: give subscribers a moment to be routed before frame 1
        deadline = time.monotonic() + SUBSCRIBER_WAIT_S
        while not pub_depth.has_subscribers() and time.monotonic() < deadline and not stop.is_set():
            stop.wait(0.05)
    try:
        while not stop.is_set():
            try:
                if source is None:
                    source = open_source()
                    log.info("sensor: device back after reconnecting")
                    wait = BACKOFF_S[0]
                cap = source.read()
            except (DeviceLost, DeviceNotFound) as e:
                if not live:
                    raise
                if source is not None:
                    log.warning("sensor: device lost (%s); reconnecting with backoff up to %.0f s", e, BACKOFF_S[1])
                    source.close()
                    source = None
                stop.wait(wait)
                wait = min(2 * wait, BACKOFF_S[1])
                continue
            if cap is None:
                break  # end of the recording
            # Pace: a fixed rate if asked, else a recording's own frame intervals.
            if fps:
                due += 1.0 / fps
            elif not live and last_device_ns is not None:
                due += max(0.0, (cap.device_time_ns - last_device_ns) * 1e-9)
            last_device_ns = cap.device_time_ns
            if not live or fps:
                delay = due - time.monotonic()
                if delay > 0:
                    stop.wait(delay)
                else:
                    due = time.monotonic()
            stamp = clock.unix_ns(cap.device_time_ns)
            bodies = skel.bodies(cap)
            pub_depth.put(messages.depth_frame(sensor_id, cap.frame_number, stamp, cap.depth, cap.depth_intrinsics))
            pub_skel.put(skeleton_message(sensor_id, cap.frame_number, stamp, bodies))
            sent += 1
    finally:
        if source is not None:
            source.close()
        skel.close()
        pub_depth.undeclare()
        pub_skel.undeclare()
        session.close()
        log.info("sensor: published %d frames", sent)
    return 0

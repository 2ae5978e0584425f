"""Intel RealSense (D4xx) through pyrealsense2: a live camera or a rosbag2 `.db3` recording, the same pipeline."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .capture import Capture, DeviceInfo, DeviceLost, DeviceNotFound, RecordingError

__all__ = ["list_devices", "RealSenseSource"]

log = logging.getLogger("teleopd.sensor.realsense")

LIVE_SIZE = (848, 480)  # the D4xx depth mode the recognition stages are characterised at
RECORDING_SUFFIXES = (".db3", ".bag")


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError as e:
        raise DeviceNotFound(f"RealSense support needs pyrealsense2: "
                             f"pip install 'teleopd[sensor-realsense]' ({e})") from None
    return rs


def list_devices() -> list[DeviceInfo]:
    """Attached RealSense cameras."""
    rs = _rs()
    return [DeviceInfo("realsense", d.get_info(rs.camera_info.serial_number), d.get_info(rs.camera_info.name))
            for d in rs.context().query_devices()]


def _intrinsics(profile) -> dict[str, float]:
    i = profile.as_video_stream_profile().get_intrinsics()
    return {"fx": i.fx, "fy": i.fy, "cx": i.ppx, "cy": i.ppy}


def _rigid(ext) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(ext.rotation, dtype=np.float64).reshape(3, 3).T  # librealsense stores column-major
    T[:3, 3] = ext.translation
    return T


class RealSenseSource:
    """Depth (z16) + colour (rgb8) captures; depth is also aligned to colour by librealsense's rs.align."""

    def __init__(self, serial: str | None = None, playback: str | None = None, fps: float | None = None):
        rs = self._rs = _rs()
        self.playback = playback
        cfg = rs.config()
        if playback:
            path = Path(playback)
            if not path.is_file():
                raise RecordingError(f"{playback}: no such recording")
            if path.suffix not in RECORDING_SUFFIXES:
                raise RecordingError(f"{playback}: a RealSense recording is a rosbag2 .db3 (or a ROS1 .bag)")
            cfg.enable_device_from_file(str(path), repeat_playback=False)
        else:
            found = list_devices()
            wanted = [d for d in found if serial is None or d.serial == serial]
            if not wanted:
                raise DeviceNotFound(
                    f"no RealSense camera{' with serial ' + serial if serial else ''} found "
                    f"(librealsense {rs.__version__} enumerated {len(found)} device(s): "
                    f"{', '.join(d.serial for d in found) or 'none'})")
            cfg.enable_device(wanted[0].serial)
            rate = int(fps or 30)
            cfg.enable_stream(rs.stream.depth, *LIVE_SIZE, rs.format.z16, rate)
            cfg.enable_stream(rs.stream.color, *LIVE_SIZE, rs.format.rgb8, rate)
        self._pipe = rs.pipeline()
        try:
            profile = self._pipe.start(cfg)
        except RuntimeError as e:
            if playback:
                raise RecordingError(f"{playback}: librealsense cannot play it ({e})") from None
            raise DeviceLost(f"RealSense {serial or ''} failed to start: {e}") from None
        device = profile.get_device()
        if playback:
            self._playback = device.as_playback()
            self._playback.set_real_time(False)  # the host paces publishing; read every frame
        self._depth_scale_mm = device.first_depth_sensor().get_depth_scale() * 1000.0
        self._align = rs.align(rs.stream.color)
        streams = {s.stream_type(): s for s in profile.get_streams()}
        if rs.stream.depth not in streams:
            raise RecordingError(f"{playback}: no depth stream") if playback else DeviceLost("no depth stream")
        self._depth_profile = streams[rs.stream.depth]
        self._color_profile = streams.get(rs.stream.color)
        self.depth_intrinsics = _intrinsics(self._depth_profile)
        self.serial = device.get_info(rs.camera_info.serial_number)

    def read(self) -> Capture | None:
        """The next capture; None at the end of a recording. Raises DeviceLost when a live camera stops."""
        ok, frames = self._pipe.try_wait_for_frames(2000 if self.playback else 1000)
        if not ok:
            if self.playback:
                if self._playback.current_status() == self._rs.playback_status.stopped:
                    return None
                raise RecordingError(f"{self.playback}: no frame within 2 s (truncated recording?)")
            raise DeviceLost(f"RealSense {self.serial}: no frames for 1 s")
        depth_f = frames.get_depth_frame()
        if not depth_f:
            return self.read()  # a colour-only frameset (streams start at different times)
        depth = np.asanyarray(depth_f.get_data())
        if self._depth_scale_mm != 1.0:
            depth = np.clip(np.rint(depth * self._depth_scale_mm), 0, 65535).astype(np.uint16)
        cap = Capture(frame_number=int(depth_f.get_frame_number()),
                      device_time_ns=int(round(depth_f.get_timestamp() * 1e6)),
                      depth=np.array(depth, dtype=np.uint16), depth_intrinsics=self.depth_intrinsics)
        color_f = frames.get_color_frame()
        if color_f and self._color_profile is not None:
            aligned = self._align.process(frames).get_depth_frame()
            reg = np.asanyarray(aligned.get_data())
            if self._depth_scale_mm != 1.0:
                reg = np.clip(np.rint(reg * self._depth_scale_mm), 0, 65535).astype(np.uint16)
            cap.color = np.array(np.asanyarray(color_f.get_data()))
            cap.color_intrinsics = _intrinsics(self._color_profile)
            cap.depth_in_color = np.array(reg, dtype=np.uint16)
            cap.color_to_depth = _rigid(self._color_profile.get_extrinsics_to(self._depth_profile))
        return cap

    def close(self) -> None:
        try:
            self._pipe.stop()
        except RuntimeError:
            pass  # already stopped (device gone)

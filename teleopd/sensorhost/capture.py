"""What every device backend hands the host: one capture, its clock, and the errors it may raise."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Capture", "DeviceClock", "DeviceNotFound", "DeviceLost", "RecordingError", "DeviceInfo"]


class DeviceNotFound(RuntimeError):
    """No device matched (the message names what was looked for)."""


class DeviceLost(RuntimeError):
    """A live device stopped delivering frames (unplugged, USB reset): the host reconnects."""


class RecordingError(RuntimeError):
    """A recording is missing, corrupt or truncated (the message names the file and the problem)."""


@dataclass(frozen=True)
class DeviceInfo:
    """One attached device as `teleopd sensor --list` prints it."""

    kind: str  # realsense, k4a, freenect
    serial: str
    name: str

    def line(self) -> str:
        """The --list line."""
        return f"{self.kind}\t{self.serial}\t{self.name}"


@dataclass
class Capture:
    """One synchronized depth + colour capture from a device or its recording.

    `depth` is the native depth image (uint16 mm, 0 = no reading) with `depth_intrinsics`: it is
    what goes out as DepthFrame, and the frame SkeletonFrame joints are expressed in. `color` is
    RGB uint8 with `color_intrinsics`; `depth_in_color` is depth registered to the colour image (by
    the SDK, or from its calibration; same size as `color`), used to lift colour landmarks to 3-D;
    `color_to_depth` is the 4x4 rigid transform taking colour-camera points into the depth camera frame.
    """

    frame_number: int
    device_time_ns: int
    depth: np.ndarray
    depth_intrinsics: dict[str, float]
    color: np.ndarray | None = None
    color_intrinsics: dict[str, float] | None = None
    depth_in_color: np.ndarray | None = None
    color_to_depth: np.ndarray = field(default_factory=lambda: np.eye(4))


class DeviceClock:
    """Maps a device's monotonic clock to Unix nanoseconds: anchored at the first frame, then it
    advances with the device clock alone (so inter-frame intervals are the device's own)."""

    def __init__(self) -> None:
        self._offset: int | None = None
        self._last_device: int | None = None

    def unix_ns(self, device_ns: int) -> int:
        """Unix time of a device timestamp; re-anchors when the device clock jumps back (a reconnect)."""
        if self._offset is None or (self._last_device is not None and device_ns < self._last_device):
            self._offset = time.time_ns() - int(device_ns)
        self._last_device = int(device_ns)
        return int(device_ns) + self._offset

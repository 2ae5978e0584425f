"""Kinect v1 through libfreenect's Python binding; a fakenect dump replays through the same binding.

libfreenect exposes no intrinsics to Python: the host uses the geometry libfreenect itself assumes
(its registration's reference plane: 120 mm at 0.1042 mm per pixel, f = 575.8 px at 640×480).
Live, depth comes registered to the RGB image (DEPTH_REGISTERED, millimetres). A fakenect dump
holds the raw 11-bit disparity stream, which fakenect replays as such (it implements no
registration): it is converted to millimetres with the usual Kinect v1 fit and taken as already
registered. Kinect v1 has no frame numbers: seq counts the frames read. Device time comes from
libfreenect's 32-bit frame timestamps (unwrapped; taken as a 60 MHz clock).
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from pathlib import Path

import numpy as np

from .capture import Capture, DeviceInfo, DeviceLost, DeviceNotFound, RecordingError

__all__ = ["list_devices", "FreenectSource", "raw_to_mm", "mm_to_raw", "INTRINSICS", "FAKENECT_LIB"]

FAKENECT_LIB = "/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so.0.5"
WIDTH, HEIGHT = 640, 480
F = 120.0 / (2 * 0.1042)  # libfreenect's reference distance / pixel size at 640 px
INTRINSICS = {"fx": F, "fy": F, "cx": 319.5, "cy": 239.5}
TICKS_PER_S = 60e6
RAW_INVALID = 2047
# z[m] = 1 / (a·raw + b): the Kinect v1 disparity fit (OpenKinect), valid for raw < 1084.
_A, _B = -0.0030711016, 3.3309495161
_freenect = None


def raw_to_mm(raw: np.ndarray) -> np.ndarray:
    """11-bit Kinect disparity to uint16 millimetres (0 = no reading)."""
    raw = raw.astype(np.float64)
    inv = _A * raw + _B
    ok = (raw < 1084) & (inv > 0)
    return np.where(ok, np.rint(1000.0 / np.where(ok, inv, 1.0)), 0).astype(np.uint16)


def mm_to_raw(mm: np.ndarray) -> np.ndarray:
    """Millimetres to 11-bit disparity (the inverse of raw_to_mm; 0 mm -> 2047, no reading)."""
    z = mm.astype(np.float64) * 1e-3
    raw = np.rint((1.0 / np.where(z > 0, z, 1.0) - _B) / _A)
    return np.where((mm > 0) & (raw >= 0) & (raw < 1084), raw, RAW_INVALID).astype(np.uint16)


def _load(fakenect: bool):
    """Import the binding once; with fakenect, its library stands in for libfreenect (same soname)."""
    global _freenect
    if _freenect is not None:
        return _freenect
    flags = sys.getdlopenflags()
    try:
        if fakenect:
            if not os.path.exists(FAKENECT_LIB):
                raise DeviceNotFound(f"fakenect playback needs Debian's libfreenect-bin ({FAKENECT_LIB} missing)")
            ctypes.CDLL(FAKENECT_LIB, mode=os.RTLD_GLOBAL)
            # fakenect lacks freenect_camera_to_world, which libfreenect_sync references but this
            # host never calls: bind lazily so the import does not fail on it.
            sys.setdlopenflags(os.RTLD_LAZY | os.RTLD_GLOBAL)
        import freenect
    except ImportError as e:
        raise DeviceNotFound(f"Kinect v1 support needs the freenect binding built against libfreenect-dev "
                             f"(make sensor-deps) ({e})") from None
    finally:
        sys.setdlopenflags(flags)
    _freenect = freenect
    return freenect


def list_devices() -> list[DeviceInfo]:
    """Attached Kinect v1 cameras (libfreenect reports no serials through Python: the index stands in)."""
    fn = _load(fakenect=False)
    ctx = fn.init()
    if ctx is None:
        return []
    try:
        n = fn.num_devices(ctx)
    finally:
        fn.shutdown(ctx)
    return [DeviceInfo("freenect", str(i), "Kinect v1 (libfreenect)") for i in range(n)]


def check_dump(path: Path) -> int:
    """Validate a fakenect dump (every indexed file present and complete); returns its INDEX.txt line count."""
    index = path / "INDEX.txt"
    if not index.is_file():
        raise RecordingError(f"{path}: not a fakenect dump (no INDEX.txt)")
    depth = 0
    lines = index.read_text().split()
    for line in lines:
        f = path / line
        kind = line[:1]
        if kind not in "dra" or line.count("-") < 2:
            raise RecordingError(f"{path}: INDEX.txt entry {line!r} is not a fakenect file name")
        if not f.is_file():
            raise RecordingError(f"{path}: {line} is listed in INDEX.txt but missing")
        if kind in "dr":
            with f.open("rb") as fh:
                header = fh.readline()
            parts = header.split()
            if len(parts) != 4 or parts[0] not in (b"P5", b"P6"):
                raise RecordingError(f"{path}: {line} has no PGM/PPM header")
            w, h, maxval = (int(p) for p in parts[1:])
            want = len(header) + w * h * (2 if kind == "d" else 3)
            if (w, h) != (WIDTH, HEIGHT) or f.stat().st_size != want:
                raise RecordingError(f"{path}: {line} is truncated or not {WIDTH}x{HEIGHT} "
                                     f"({f.stat().st_size} bytes, expected {want})")
            depth += kind == "d"
    if depth == 0:
        raise RecordingError(f"{path}: the dump holds no depth frames")
    return len(lines)


class FreenectSource:
    """Depth (registered to RGB) + RGB from libfreenect's event API: read() pumps process_events until
    one depth and one RGB frame arrived (with fakenect every call replays one line of the dump, so a
    recording is read frame by frame, none skipped, and its end is known)."""

    def __init__(self, serial: str | None = None, playback: str | None = None, fps: float | None = None):
        self.playback = playback
        self.index = int(serial) if serial else 0
        if playback:
            self._lines_left = check_dump(Path(playback))
            os.environ["FAKENECT_PATH"] = str(Path(playback).resolve())
        fn = self._fn = _load(fakenect=bool(playback))
        self._ctx = fn.init()
        if self._ctx is None:
            raise DeviceNotFound("no Kinect v1 found: libfreenect could not initialise USB (no access?)")
        found = fn.num_devices(self._ctx)
        self._dev = fn.open_device(self._ctx, self.index) if found > self.index else None
        if self._dev is None:
            fn.shutdown(self._ctx)
            raise DeviceNotFound(f"no Kinect v1 #{self.index} found (libfreenect enumerated {found} device(s) on USB)")
        depth_format = fn.DEPTH_11BIT if playback else fn.DEPTH_REGISTERED
        fn.set_depth_mode(self._dev, fn.RESOLUTION_MEDIUM, depth_format)
        fn.set_video_mode(self._dev, fn.RESOLUTION_MEDIUM, fn.VIDEO_RGB)
        self._depth = self._video = None
        fn.set_depth_callback(self._dev, self._on_depth)
        fn.set_video_callback(self._dev, self._on_video)
        fn.start_depth(self._dev)
        fn.start_video(self._dev)
        self._seq = 0
        self._ticks = None

    def _on_depth(self, _dev, data, ts) -> None:
        self._depth = (np.array(data, dtype=np.uint16), int(ts))

    def _on_video(self, _dev, data, ts) -> None:
        self._video = np.array(data, dtype=np.uint8)

    def _device_ns(self, ts: int) -> int:
        if self._ticks is None:
            self._ticks = ts
        else:  # unwrap the 32-bit counter
            self._ticks += (ts - (self._ticks & 0xFFFFFFFF)) & 0xFFFFFFFF
        return int(self._ticks / TICKS_PER_S * 1e9)

    def read(self) -> Capture | None:
        """The next capture; None at the end of a dump. Raises DeviceLost when the live Kinect stops."""
        self._depth = self._video = None
        deadline = time.monotonic() + 1.0
        while self._depth is None or self._video is None:
            if self.playback:
                if self._lines_left == 0:
                    return None  # fakenect blocks forever past its last line: stop at it
                self._lines_left -= 1
            elif time.monotonic() > deadline:
                raise DeviceLost(f"Kinect v1 #{self.index}: no frames for 1 s")
            if self._fn.process_events(self._ctx) < 0:
                raise DeviceLost(f"Kinect v1 #{self.index}: libfreenect lost the device")
        depth_raw, ts = self._depth
        depth = raw_to_mm(depth_raw) if self.playback else depth_raw
        self._seq += 1
        return Capture(frame_number=self._seq, device_time_ns=self._device_ns(ts), depth=depth,
                       depth_intrinsics=INTRINSICS, color=self._video, color_intrinsics=INTRINSICS,
                       depth_in_color=depth)

    def close(self) -> None:
        for stop in (self._fn.stop_depth, self._fn.stop_video):
            stop(self._dev)
        self._fn.close_device(self._dev)
        self._fn.shutdown(self._ctx)

"""Azure Kinect / Orbbec Femto (K4A mode) through libk4a 1.4 and libk4arecord: a live device or an `.mkv`.

The libraries are the ones the `pyk4a-bundle` wheel ships. Its compiled Python module is built
against numpy 1.x and does not import under numpy 2 (which the rest of teleopd needs), so this
backend calls the same C API pyk4a wraps through ctypes: k4a_device_* / k4a_playback_* for
captures and calibration; depth is registered to colour on the CPU from that calibration (the SDK's
k4a_transformation_* needs its GPU transform engine, which does not start without OpenGL). K4A has no
frame numbers: seq is the depth timestamp divided by the frame period (gaps show as seq gaps).
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
from ctypes import (
    POINTER,
    Structure,
    byref,
    c_bool,
    c_char_p,
    c_float,
    c_int,
    c_int32,
    c_size_t,
    c_uint,
    c_uint32,
    c_uint64,
    c_void_p,
)
from pathlib import Path

import numpy as np

from .capture import Capture, DeviceInfo, DeviceLost, DeviceNotFound, RecordingError

__all__ = ["list_devices", "K4ASource", "lib", "Calibration", "DeviceConfiguration", "FORMAT", "DEPTH_MODE",
           "COLOR_RESOLUTION", "FPS"]

FORMAT = {"mjpg": 0, "bgra32": 3, "depth16": 4}
COLOR_RESOLUTION = {"off": 0, "720p": 1}
DEPTH_MODE = {"off": 0, "nfov_unbinned": 2}
FPS = {5: 0, 15: 1, 30: 2}
SUCCEEDED, STREAM_EOF, WAIT_TIMEOUT = 0, 2, 2
CALIB_DEPTH, CALIB_COLOR = 0, 1


class Extrinsics(Structure):
    _fields_ = [("rotation", c_float * 9), ("translation", c_float * 3)]  # translation in mm


class Intrinsics(Structure):
    _fields_ = [("type", c_int), ("parameter_count", c_uint), ("parameters", c_float * 15)]  # cx cy fx fy ...


class Camera(Structure):
    _fields_ = [("extrinsics", Extrinsics), ("intrinsics", Intrinsics), ("resolution_width", c_int),
                ("resolution_height", c_int), ("metric_radius", c_float)]


class Calibration(Structure):
    """k4a_calibration_t."""

    _fields_ = [("depth", Camera), ("color", Camera), ("extrinsics", (Extrinsics * 4) * 4), ("depth_mode", c_int),
                ("color_resolution", c_int)]


class DeviceConfiguration(Structure):
    """k4a_device_configuration_t."""

    _fields_ = [("color_format", c_int), ("color_resolution", c_int), ("depth_mode", c_int), ("camera_fps", c_int),
                ("synchronized_images_only", c_bool), ("depth_delay_off_color_usec", c_int32),
                ("wired_sync_mode", c_int), ("subordinate_delay_off_master_usec", c_uint32),
                ("disable_streaming_indicator", c_bool)]


class RecordConfiguration(Structure):
    """k4a_record_configuration_t."""

    _fields_ = [("color_format", c_int), ("color_resolution", c_int), ("depth_mode", c_int), ("camera_fps", c_int),
                ("color_track_enabled", c_bool), ("depth_track_enabled", c_bool), ("ir_track_enabled", c_bool),
                ("imu_track_enabled", c_bool), ("depth_delay_off_color_usec", c_int32), ("wired_sync_mode", c_int),
                ("subordinate_delay_off_master_usec", c_uint32), ("start_timestamp_offset_usec", c_uint32)]


_PROTOTYPES = {
    # name: (restype, argtypes)
    "k4a_device_get_installed_count": (c_uint32, []),
    "k4a_device_open": (c_int, [c_uint32, POINTER(c_void_p)]),
    "k4a_device_close": (None, [c_void_p]),
    "k4a_device_get_serialnum": (c_int, [c_void_p, c_char_p, POINTER(c_size_t)]),
    "k4a_device_start_cameras": (c_int, [c_void_p, POINTER(DeviceConfiguration)]),
    "k4a_device_stop_cameras": (None, [c_void_p]),
    "k4a_device_get_capture": (c_int, [c_void_p, POINTER(c_void_p), c_int32]),
    "k4a_device_get_calibration": (c_int, [c_void_p, c_int, c_int, POINTER(Calibration)]),
    "k4a_capture_create": (c_int, [POINTER(c_void_p)]),
    "k4a_capture_release": (None, [c_void_p]),
    "k4a_capture_get_depth_image": (c_void_p, [c_void_p]),
    "k4a_capture_get_color_image": (c_void_p, [c_void_p]),
    "k4a_capture_set_depth_image": (None, [c_void_p, c_void_p]),
    "k4a_capture_set_color_image": (None, [c_void_p, c_void_p]),
    "k4a_image_create": (c_int, [c_int, c_int, c_int, c_int, POINTER(c_void_p)]),
    "k4a_image_create_from_buffer": (c_int, [c_int, c_int, c_int, c_int, c_void_p, c_size_t, c_void_p, c_void_p,
                                             POINTER(c_void_p)]),
    "k4a_image_get_buffer": (c_void_p, [c_void_p]),
    "k4a_image_get_size": (c_size_t, [c_void_p]),
    "k4a_image_get_width_pixels": (c_int, [c_void_p]),
    "k4a_image_get_height_pixels": (c_int, [c_void_p]),
    "k4a_image_get_stride_bytes": (c_int, [c_void_p]),
    "k4a_image_get_device_timestamp_usec": (c_uint64, [c_void_p]),
    "k4a_image_set_device_timestamp_usec": (None, [c_void_p, c_uint64]),
    "k4a_image_release": (None, [c_void_p]),
    "k4a_playback_open": (c_int, [c_char_p, POINTER(c_void_p)]),
    "k4a_playback_close": (None, [c_void_p]),
    "k4a_playback_get_calibration": (c_int, [c_void_p, POINTER(Calibration)]),
    "k4a_playback_get_record_configuration": (c_int, [c_void_p, POINTER(RecordConfiguration)]),
    "k4a_playback_set_color_conversion": (c_int, [c_void_p, c_int]),
    "k4a_playback_get_next_capture": (c_int, [c_void_p, POINTER(c_void_p)]),
    "k4a_record_create": (c_int, [c_char_p, c_void_p, DeviceConfiguration, POINTER(c_void_p)]),
    "k4a_record_add_tag": (c_int, [c_void_p, c_char_p, c_char_p]),
    "k4a_record_add_attachment": (c_int, [c_void_p, c_char_p, c_void_p, c_size_t]),
    "k4a_record_write_header": (c_int, [c_void_p]),
    "k4a_record_write_capture": (c_int, [c_void_p, c_void_p]),
    "k4a_record_flush": (c_int, [c_void_p]),
    "k4a_record_close": (None, [c_void_p]),
}
_lib = None


class _Lib:
    """libk4a + libk4arecord with typed prototypes."""

    def __init__(self, k4a: ctypes.CDLL, record: ctypes.CDLL):
        for name, (res, args) in _PROTOTYPES.items():
            fn = getattr(record if name.startswith(("k4a_playback", "k4a_record")) else k4a, name)
            fn.restype, fn.argtypes = res, args
            setattr(self, name.removeprefix("k4a_"), fn)


def lib() -> _Lib:
    """The bundled libraries, loaded once (DeviceNotFound when pyk4a-bundle is not installed)."""
    global _lib
    if _lib is None:
        spec = importlib.util.find_spec("pyk4a")
        libs = Path(spec.origin).parents[1] / "pyk4a_bundle.libs" if spec and spec.origin else None
        found = {n: sorted(glob.glob(str(libs / f"{n}-*.so*"))) if libs else [] for n in ("libk4a", "libk4arecord")}
        if not all(found.values()):
            raise DeviceNotFound("Azure Kinect support needs libk4a from the pyk4a-bundle wheel: "
                                 "pip install 'teleopd[sensor-k4a]'")
        # libk4a logs to stdout, where `teleopd sensor --list` prints its devices; the host reports errors itself.
        os.environ.setdefault("K4A_ENABLE_LOG_TO_STDOUT", "0")
        k4a = ctypes.CDLL(found["libk4a"][0], mode=os.RTLD_GLOBAL)
        _lib = _Lib(k4a, ctypes.CDLL(found["libk4arecord"][0], mode=os.RTLD_GLOBAL))
    return _lib


def list_devices() -> list[DeviceInfo]:
    """Attached Azure Kinect / Femto devices."""
    k = lib()
    out = []
    for i in range(k.device_get_installed_count()):
        dev = c_void_p()
        if k.device_open(i, byref(dev)) != SUCCEEDED:
            continue  # in use by another process
        size = c_size_t(64)
        buf = ctypes.create_string_buffer(64)
        serial = buf.value.decode() if k.device_get_serialnum(dev, buf, byref(size)) == SUCCEEDED else str(i)
        k.device_close(dev)
        out.append(DeviceInfo("k4a", serial, "Azure Kinect / Orbbec Femto (K4A)"))
    return out


def camera_intrinsics(cam: Camera) -> dict[str, float]:
    """fx, fy, cx, cy of a k4a_calibration_camera_t (the SDK's per-mode, pixel-unit values)."""
    p = cam.intrinsics.parameters
    return {"fx": p[2], "fy": p[3], "cx": p[0], "cy": p[1]}


def color_to_depth(cal: Calibration) -> np.ndarray:
    """4x4 transform (metres) from the colour camera to the depth camera."""
    e = cal.extrinsics[CALIB_COLOR][CALIB_DEPTH]
    T = np.eye(4)
    T[:3, :3] = np.asarray(e.rotation, dtype=np.float64).reshape(3, 3)
    T[:3, 3] = np.asarray(e.translation, dtype=np.float64) * 1e-3
    return T


def _image(k: _Lib, img: int, dtype, channels: int = 1) -> np.ndarray:
    """A copy of a k4a image's pixels (rows cut to width: strides may pad)."""
    h, w, stride = k.image_get_height_pixels(img), k.image_get_width_pixels(img), k.image_get_stride_bytes(img)
    raw = (ctypes.c_uint8 * (h * stride)).from_address(k.image_get_buffer(img))
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(h, stride)[:, : w * channels * np.dtype(dtype).itemsize]
    pixels = rows.copy().view(dtype)
    return pixels.reshape(h, w, channels) if channels > 1 else pixels


def camera_model(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV camera matrix and distortion (k1 k2 p1 p2 k3 k4 k5 k6) of a k4a camera: its Brown-Conrady
    model is OpenCV's rational model (k4a orders the parameters cx cy fx fy k1..k6 codx cody p2 p1)."""
    p = list(cam.intrinsics.parameters)
    K = np.array([[p[2], 0.0, p[0]], [0.0, p[3], p[1]], [0.0, 0.0, 1.0]])
    return K, np.array([p[4], p[5], p[13], p[12], p[6], p[7], p[8], p[9]])


class Registration:
    """Depth registered to colour on the CPU from the SDK's calibration: each depth pixel is lifted
    (its undistorted ray times its depth), moved into the colour camera and projected with the
    colour lens model (a precomputed undistorted-to-distorted pixel map); the nearest reading wins
    where several land on one colour pixel. (The SDK's
    own k4a_transformation_depth_image_to_color_camera does this on the GPU and needs OpenGL.)"""

    def __init__(self, cal: Calibration):
        import cv2

        Kd, dd = camera_model(cal.depth)
        self._Kc, self._dc = camera_model(cal.color)
        w, h = cal.depth.resolution_width, cal.depth.resolution_height
        self.color_shape = (cal.color.resolution_height, cal.color.resolution_width)
        uv = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)), -1).reshape(-1, 1, 2)
        self._rays = cv2.undistortPoints(uv, Kd, dd).reshape(-1, 2)
        hc, wc = self.color_shape
        self._map_u, self._map_v = cv2.initUndistortRectifyMap(self._Kc, self._dc, None, self._Kc, (wc, hc),
                                                               cv2.CV_32FC1)
        e = cal.extrinsics[CALIB_DEPTH][CALIB_COLOR]
        self._R = np.asarray(e.rotation, dtype=np.float64).reshape(3, 3)
        self._t = np.asarray(e.translation, dtype=np.float64) * 1e-3

    def __call__(self, depth: np.ndarray) -> np.ndarray:
        """uint16 mm depth in the colour image (0 = no reading)."""
        z = depth.reshape(-1).astype(np.float64) * 1e-3
        ok = z > 0
        P = np.c_[self._rays[ok] * z[ok, None], z[ok]] @ self._R.T + self._t
        P = P[P[:, 2] > 0.05]
        (fx, _, cx), (_, fy, cy), _ = self._Kc
        h, w = self.color_shape
        ui = np.rint(fx * P[:, 0] / P[:, 2] + cx).astype(np.int64)
        vi = np.rint(fy * P[:, 1] / P[:, 2] + cy).astype(np.int64)
        ok = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
        P, ui, vi = P[ok], ui[ok], vi[ok]
        # The lens: where each ideal (undistorted) pixel lands in the real colour image.
        iu, iv = np.rint(self._map_u[vi, ui]).astype(np.int64), np.rint(self._map_v[vi, ui]).astype(np.int64)
        inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
        idx = iv[inside] * w + iu[inside]
        zmm = np.rint(P[inside, 2] * 1000).astype(np.uint16)
        order = np.lexsort((zmm, idx))  # by pixel, nearest first
        first = np.unique(idx[order], return_index=True)[1]
        out = np.zeros(h * w, dtype=np.uint16)
        out[idx[order][first]] = zmm[order][first]
        return out.reshape(h, w)


class K4ASource:
    """Depth (NFOV unbinned) + colour (720p, BGRA) captures; depth also registered to colour."""

    def __init__(self, serial: str | None = None, playback: str | None = None, fps: float | None = None):
        k = self._k = lib()
        self.playback = playback
        self._handle = c_void_p()
        self._cal = Calibration()
        if playback:
            if not Path(playback).is_file():
                raise RecordingError(f"{playback}: no such recording")
            if k.playback_open(str(playback).encode(), byref(self._handle)) != SUCCEEDED:
                raise RecordingError(f"{playback}: libk4arecord cannot open it (not a K4A Matroska file, or corrupt)")
            if k.playback_get_calibration(self._handle, byref(self._cal)) != SUCCEEDED:
                k.playback_close(self._handle)
                raise RecordingError(f"{playback}: no usable calibration (calibration.json with IMU entries)")
            rc = RecordConfiguration()
            k.playback_get_record_configuration(self._handle, byref(rc))
            if not rc.depth_track_enabled:
                k.playback_close(self._handle)
                raise RecordingError(f"{playback}: the recording has no depth track")
            self._period_us = 1e6 / {0: 5, 1: 15, 2: 30}[rc.camera_fps]
            if rc.color_track_enabled and k.playback_set_color_conversion(self._handle, FORMAT["bgra32"]) != SUCCEEDED:
                k.playback_close(self._handle)
                raise RecordingError(f"{playback}: cannot decode its colour track to BGRA")
        else:
            wanted = [i for i, d in enumerate(list_devices()) if serial is None or d.serial == serial]
            if not wanted:
                raise DeviceNotFound(f"no Azure Kinect / Femto{' with serial ' + serial if serial else ''} found "
                                     f"(libk4a sees {k.device_get_installed_count()} device(s))")
            if k.device_open(wanted[0], byref(self._handle)) != SUCCEEDED:
                raise DeviceLost("the K4A device could not be opened")
            rate = min(FPS, key=lambda f: abs(f - (fps or 30)))
            self._period_us = 1e6 / rate
            cfg = DeviceConfiguration(FORMAT["bgra32"], COLOR_RESOLUTION["720p"], DEPTH_MODE["nfov_unbinned"],
                                      FPS[rate], True, 0, 0, 0, False)
            if (k.device_get_calibration(self._handle, cfg.depth_mode, cfg.color_resolution, byref(self._cal))
                    != SUCCEEDED or k.device_start_cameras(self._handle, byref(cfg)) != SUCCEEDED):
                k.device_close(self._handle)
                raise DeviceLost("the K4A device did not start its cameras")
        self._register = Registration(self._cal)
        self.depth_intrinsics = camera_intrinsics(self._cal.depth)
        self.color_intrinsics = camera_intrinsics(self._cal.color)
        self._c2d = color_to_depth(self._cal)

    def _next(self) -> int | None:
        cap = c_void_p()
        if self.playback:
            r = self._k.playback_get_next_capture(self._handle, byref(cap))
            if r == STREAM_EOF:
                return None
            if r != SUCCEEDED:
                raise RecordingError(f"{self.playback}: a capture cannot be read (truncated or corrupt)")
        else:
            r = self._k.device_get_capture(self._handle, byref(cap), 1000)
            if r != SUCCEEDED:
                raise DeviceLost("K4A: no capture for 1 s" if r == WAIT_TIMEOUT else "K4A: the device failed")
        return cap.value

    def read(self) -> Capture | None:
        """The next capture with depth; None at the end of a recording."""
        k = self._k
        while True:
            cap = self._next()
            if cap is None:
                return None
            depth_img = k.capture_get_depth_image(cap)
            if depth_img:
                break
            k.capture_release(cap)  # a colour- or IMU-only capture
        try:
            depth = _image(k, depth_img, np.uint16)
            t_us = k.image_get_device_timestamp_usec(depth_img)
            out = Capture(frame_number=int(round(t_us / self._period_us)), device_time_ns=int(t_us) * 1000,
                          depth=depth, depth_intrinsics=self.depth_intrinsics, color_to_depth=self._c2d)
            color_img = k.capture_get_color_image(cap)
            if color_img:
                out.color = np.ascontiguousarray(_image(k, color_img, np.uint8, 4)[..., 2::-1])
                out.color_intrinsics = self.color_intrinsics
                out.depth_in_color = self._register(depth)
                k.image_release(color_img)
            return out
        finally:
            k.image_release(depth_img)
            k.capture_release(cap)

    def close(self) -> None:
        if self.playback:
            self._k.playback_close(self._handle)
        else:
            self._k.device_stop_cameras(self._handle)
            self._k.device_close(self._handle)

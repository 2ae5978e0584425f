"""Device recordings of simulator scenarios, written by each SDK's own recorder (for tests and benchmarks).

Depth is the simulator's (noise model included). Colour is rendered from the same viewpoint (the
colour camera coincides with the depth camera, identity extrinsics): the scene shaded by its
surface normals, the person in a blue shirt with skin-coloured forearms and hands, and a real face
(scikit-image's astronaut photograph) pasted over the head, because MediaPipe's person detector
needs a face to find a person and to tell front from back. What this covers: the pose model tracks
the rendered arm (the wrist lands within ~10 px of the true hand in pick_and_place); it says
nothing about its accuracy on real people, which the photograph test measures.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

import numpy as np

from ..sim.raycast import PERSON_BASE
from ..sim.scenarios import play
from ..sim.sensor import Sensor

__all__ = ["SimCapture", "sim_captures", "composite_color", "write_realsense", "write_fakenect", "write_k4a",
           "k4a_calibration_json"]

SHIRT = np.array([40.0, 70.0, 160.0])
SKIN = np.array([225.0, 180.0, 150.0])
WALL = 170.0
LIGHT = np.array([0.3, -0.5, -1.0]) / np.linalg.norm([0.3, -0.5, -1.0])


class SimCapture:
    """One rendered frame: depth (uint16 mm), colour (RGB), the true joints and hand states."""

    def __init__(self, depth: np.ndarray, color: np.ndarray, truth: dict):
        self.depth, self.color, self.truth = depth, color, truth


def _face() -> np.ndarray:
    from skimage import data  # the astronaut photograph (Eileen Collins, NASA, public domain)

    return data.astronaut()[40:215, 160:300]


def composite_color(frame, sensor: Sensor, face: np.ndarray) -> np.ndarray:
    """RGB image of a rendered frame (see the module docstring)."""
    import cv2

    z = np.where(np.isfinite(frame.ideal), frame.ideal, 6.0).astype(np.float64)
    h, w = z.shape
    us, vs = np.meshgrid(np.arange(w), np.arange(h))
    P = np.stack([(us - sensor.cx) * z / sensor.fx, (vs - sensor.cy) * z / sensor.fy, z], -1)
    n = np.cross(np.gradient(P, axis=1), np.gradient(P, axis=0))
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    shade = 0.35 + 0.65 * np.abs(n @ LIGHT)
    lab = frame.labels.astype(np.int32)
    person = lab >= PERSON_BASE
    part = (lab - PERSON_BASE) % 4
    base = np.full((h, w, 3), WALL)
    base[person & (part == 0)] = SHIRT
    base[person & (part > 0)] = SKIN
    for j in frame.joints:
        arms = np.zeros((h, w), np.uint8)
        r = max(1, int(0.06 * sensor.fx / max(j["elbow_right"][2], 0.3)))
        for side in ("left", "right"):
            pts = [sensor.project(np.asarray(j[f"{k}_{side}"])) for k in ("elbow", "wrist", "hand")]
            for a, b in zip(pts[:-1], pts[1:]):
                cv2.line(arms, tuple(int(c) for c in a), tuple(int(c) for c in b), 1, 2 * r)
        base[(arms > 0) & person & (part == 0)] = SKIN
    img = base * shade[..., None]
    for j in frame.joints:  # the face last, unshaded: it is a photograph
        hc = sensor.project(np.asarray(j["head"]))
        hr = 0.13 * sensor.fx / j["head"][2]
        fh = int(2.2 * hr)
        fw = int(fh * face.shape[1] / face.shape[0])
        if fh < 4:
            continue
        patch = cv2.resize(face, (fw, fh), interpolation=cv2.INTER_AREA).astype(np.float64)
        y0, x0 = int(hc[1] - fh / 2), int(hc[0] - fw / 2)
        ys, xs = slice(max(0, y0), min(h, y0 + fh)), slice(max(0, x0), min(w, x0 + fw))
        sub = person[ys, xs]
        img[ys, xs][sub] = patch[ys.start - y0: ys.stop - y0, xs.start - x0: xs.stop - x0][sub]
    return np.clip(img, 0, 255).astype(np.uint8)


def sim_captures(scenario: str, seed: int, sensor: Sensor | None = None, frames: int | None = None,
                 fps: float = 30.0) -> Iterator[SimCapture]:
    """Render a scenario into depth + colour captures (every frame, dropouts included)."""
    sensor = sensor or Sensor()
    face = _face()
    for k, (frame, truth, _step) in enumerate(play(scenario, seed, sensor, fps)):
        if frames is not None and k >= frames:
            return
        yield SimCapture(frame.depth.copy(), composite_color(frame, sensor, face), truth)


def _video_stream(rs, stream, uid: int, sensor: Sensor, fmt, bpp: int, fps: int):
    p = rs.video_stream()
    p.type, p.index, p.uid = stream, 0, uid
    p.width, p.height, p.fps, p.bpp, p.fmt = sensor.width, sensor.height, fps, bpp, fmt
    intr = rs.intrinsics()
    intr.width, intr.height = sensor.width, sensor.height
    intr.fx, intr.fy, intr.ppx, intr.ppy = sensor.fx, sensor.fy, sensor.cx, sensor.cy
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    p.intrinsics = intr
    return p


def write_realsense(path: str | os.PathLike, captures, sensor: Sensor, fps: int = 30,
                    first_frame: int = 1) -> int:
    """Record captures to a rosbag2 .db3 with rs.software_device + rs.recorder; returns the frame count."""
    import pyrealsense2 as rs

    path = Path(path)
    path.unlink(missing_ok=True)
    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "teleopd simulator (software device)")
    dev.register_info(rs.camera_info.serial_number, "SIM00001")
    ds, cs = dev.add_sensor("Stereo Module"), dev.add_sensor("RGB Camera")
    dp = ds.add_video_stream(_video_stream(rs, rs.stream.depth, 0, sensor, rs.format.z16, 2, fps))
    cp = cs.add_video_stream(_video_stream(rs, rs.stream.color, 1, sensor, rs.format.rgb8, 3, fps))
    ds.add_read_only_option(rs.option.depth_units, 0.001)
    ext = rs.extrinsics()
    ext.rotation, ext.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0, 0.0, 0.0]
    dp.register_extrinsics_to(cp, ext)
    recorder = rs.recorder(str(path), dev)
    ds.open(dp)
    cs.open(cp)
    sink = rs.syncer()
    ds.start(sink)
    cs.start(sink)
    n = 0
    for n, cap in enumerate(captures, start=1):
        stamp_ms = 1000.0 * (n - 1) / fps
        for s, prof, arr, bpp in ((ds, dp, cap.depth, 2), (cs, cp, cap.color, 3)):
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(arr).tobytes()
            f.bpp, f.stride = bpp, sensor.width * bpp
            f.timestamp, f.domain = stamp_ms, rs.timestamp_domain.hardware_clock
            f.frame_number = first_frame + n - 1
            f.profile = prof.as_video_stream_profile()
            if s is ds:
                f.depth_units = 0.001
            s.on_video_frame(f)
    for s in (ds, cs):
        s.stop()
        s.close()
    del recorder  # flushes and closes the bag
    return n


def write_fakenect(directory: str | os.PathLike, captures, fps: float = 30.0) -> int:
    """Write captures as a fakenect dump (INDEX.txt, raw 11-bit depth PGMs, RGB PPMs); returns the frame count."""
    from .kinect1 import HEIGHT, TICKS_PER_S, WIDTH, mm_to_raw

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    lines, n = [], 0
    for n, cap in enumerate(captures, start=1):
        if cap.depth.shape != (HEIGHT, WIDTH):
            raise ValueError(f"fakenect dumps are {WIDTH}x{HEIGHT}, got {cap.depth.shape[1]}x{cap.depth.shape[0]}")
        t = 1.0e9 + (n - 1) / fps  # fakenect replays with the gaps between these wall-clock times
        ticks = int(round((n - 1) * TICKS_PER_S / fps))
        for kind, header, data in (("d", b"P5 640 480 65535\n", mm_to_raw(cap.depth).astype("<u2")),
                                   ("r", b"P6 640 480 255\n", cap.color)):
            name = f"{kind}-{t:.6f}-{ticks}.{'pgm' if kind == 'd' else 'ppm'}"
            (out / name).write_bytes(header + np.ascontiguousarray(data).tobytes())
            lines.append(name)
    (out / "INDEX.txt").write_text("\n".join(lines) + "\n")
    return n


K4A_DEPTH_PAD = 48  # 640x480 frames sit in the 640x576 NFOV image with 48 empty rows above and below
K4A_COLOR_SCALE, K4A_COLOR_PAD = 1.5, 160  # and colour 640x480 -> 960x720, 160 px each side of 1280x720


def _k4a_camera(location: str, purpose: str, params: list[float], sensor_wh: tuple[int, int], rt=None) -> dict:
    return {"Intrinsics": {"ModelParameterCount": 14, "ModelParameters": params + [0.0] * 10,
                           "ModelType": "CALIBRATION_LensDistortionModelBrownConrady"},
            "Location": location, "Purpose": purpose, "MetricRadius": 0,
            "Rt": rt or {"Rotation": [1, 0, 0, 0, 1, 0, 0, 0, 1], "Translation": [0, 0, 0]},
            "SensorHeight": sensor_wh[1], "SensorWidth": sensor_wh[0], "Shutter": "CALIBRATION_ShutterTypeUndefined",
            "ThermalAdjustmentParams": {"Params": [0] * 12}}


def _k4a_imu(kind: str, rt: dict) -> dict:
    return {"BiasTemperatureModel": [0.0] * 12, "BiasUncertainty": [1e-4] * 3,
            "Id": "CALIBRATION_InertialSensorId_LSM6DSM",
            "MixingMatrixTemperatureModel": [1.0 if i in (0, 16, 32) else 0.0 for i in range(36)],
            "ModelTypeMask": 16 if kind == "Gyro" else 56, "Noise": [1e-3] * 3 + [0.0] * 3, "Rt": rt,
            "SecondOrderScaling": [0.0] * 9, "SensorType": f"CALIBRATION_InertialSensorType_{kind}",
            "TemperatureBounds": [5, 60], "TemperatureC": 0}


def k4a_calibration_json(sensor: Sensor) -> str:
    """Raw Azure Kinect calibration for the padded geometry (no distortion, colour camera = depth camera).

    Raw intrinsics are normalized to the sensor and 0-cornered: NFOV unbinned is the 640x576 window
    at (192, 180) of the 1024x1024 depth sensor; 720p is 1280x960 (4:3) cropped by 120 rows.
    """
    import json

    cx, cy = sensor.cx, sensor.cy + K4A_DEPTH_PAD
    depth = [(cx + 0.5 + 192) / 1024, (cy + 0.5 + 180) / 1024, sensor.fx / 1024, sensor.fy / 1024]
    s = K4A_COLOR_SCALE
    ccx, ccy = (sensor.cx + 0.5) * s - 0.5 + K4A_COLOR_PAD, (sensor.cy + 0.5) * s - 0.5
    color = [(ccx + 0.5) / 1280, (ccy + 0.5 + 120) / 960, sensor.fx * s / 1280, sensor.fy * s / 960]
    imu_rt = {"Rotation": [0, 0, -1, -1, 0, 0, 0, 1, 0], "Translation": [0, 0, 0]}
    return json.dumps({"CalibrationInformation": {
        "Cameras": [
            _k4a_camera("CALIBRATION_CameraLocationD0", "CALIBRATION_CameraPurposeDepth", depth, (1024, 1024)),
            _k4a_camera("CALIBRATION_CameraLocationPV0", "CALIBRATION_CameraPurposePhotoVideo", color, (4096, 3072))],
        "InertialSensors": [_k4a_imu("Gyro", imu_rt), _k4a_imu("Accelerometer", imu_rt)],
        "Metadata": {"SerialId": "SIM000000001", "FactoryCalDate": "", "Version": {"Major": 1, "Minor": 2},
                     "DeviceName": "teleopd-simulator", "Notes": ""}}})


def write_k4a(path: str | os.PathLike, captures, sensor: Sensor, fps: int = 30) -> int:
    """Record 640x480 captures to an Azure Kinect .mkv with libk4arecord (NFOV unbinned depth, 720p MJPG colour)."""
    import ctypes

    import cv2

    from . import k4a

    k = k4a.lib()
    path = Path(path)
    path.unlink(missing_ok=True)
    cfg = k4a.DeviceConfiguration(k4a.FORMAT["mjpg"], k4a.COLOR_RESOLUTION["720p"], k4a.DEPTH_MODE["nfov_unbinned"],
                                  k4a.FPS[fps], True, 0, 0, 0, False)
    rec = ctypes.c_void_p()
    if k.record_create(str(path).encode(), None, cfg, ctypes.byref(rec)) != 0:
        raise RuntimeError(f"k4a_record_create failed for {path}")
    calib = k4a_calibration_json(sensor).encode()
    k.record_add_tag(rec, b"K4A_DEVICE_SERIAL_NUMBER", b"SIM000000001")
    k.record_add_tag(rec, b"K4A_CALIBRATION_FILE", b"calibration.json")
    k.record_add_attachment(rec, b"calibration.json", calib, len(calib))
    if k.record_write_header(rec) != 0:
        raise RuntimeError("k4a_record_write_header failed")
    n = 0
    for n, c in enumerate(captures, start=1):
        t_us = int(round((n - 1) * 1e6 / fps)) + 200_000  # K4A device clocks do not start at 0
        depth = np.zeros((576, 640), np.uint16)
        depth[K4A_DEPTH_PAD:K4A_DEPTH_PAD + 480] = c.depth
        color = np.zeros((720, 1280, 3), np.uint8)
        color[:, K4A_COLOR_PAD:K4A_COLOR_PAD + 960] = cv2.resize(c.color, (960, 720), interpolation=cv2.INTER_LINEAR)
        jpeg = cv2.imencode(".jpg", color[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
        cap, dimg, cimg = ctypes.c_void_p(), ctypes.c_void_p(), ctypes.c_void_p()
        k.capture_create(ctypes.byref(cap))
        k.image_create(k4a.FORMAT["depth16"], 640, 576, 1280, ctypes.byref(dimg))
        ctypes.memmove(k.image_get_buffer(dimg), depth.ctypes.data, depth.nbytes)
        jbuf = ctypes.create_string_buffer(jpeg, len(jpeg))
        k.image_create_from_buffer(k4a.FORMAT["mjpg"], 1280, 720, 0, ctypes.addressof(jbuf), len(jpeg), None, None,
                                   ctypes.byref(cimg))
        for img in (dimg, cimg):
            k.image_set_device_timestamp_usec(img, t_us)
        k.capture_set_depth_image(cap, dimg)
        k.capture_set_color_image(cap, cimg)
        ok = k.record_write_capture(rec, cap)
        for img in (dimg, cimg):
            k.image_release(img)
        k.capture_release(cap)
        if ok != 0:
            raise RuntimeError(f"k4a_record_write_capture failed at frame {n}")
    k.record_flush(rec)
    k.record_close(rec)
    return n

"""`teleopd sensor` faults: no device, corrupt or truncated recordings, a device lost mid-run; --list and --help."""

from __future__ import annotations

import logging
import subprocess
import sys
import threading

import numpy as np
import pytest

from teleopd import messages
from teleopd.config import ZenohConfig
from teleopd.sensorhost import recordings
from teleopd.sensorhost.capture import Capture, DeviceLost, DeviceNotFound
from teleopd.sensorhost.host import run_host
from teleopd.sim.sensor import Sensor

from .conftest import ROOT, client_session, free_port

SMALL = Sensor().scaled(0.25)  # 160x120: fast recordings


def _sensor(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "teleopd", "sensor", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


class _Frames:
    """A few blank captures as recordings carry them."""

    def __init__(self, n: int, shape=(120, 160)):
        self.items = [recordings.SimCapture(np.full(shape, 2000, np.uint16), np.zeros((*shape, 3), np.uint8), {})
                      for _ in range(n)]

    def __iter__(self):
        return iter(self.items)


def test_list_with_no_device_is_empty_and_succeeds():
    """--list prints no device line and exits 0."""
    r = _sensor("--list")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


def test_help_names_every_device_and_playback():
    """--help names realsense, k4a, freenect and --playback."""
    r = _sensor("--help")
    assert r.returncode == 0
    for word in ("realsense", "k4a", "freenect", "--playback", "--serial", "--fps", "--sensor-id"):
        assert word in r.stdout


@pytest.mark.parametrize("kind, looked_for", [("realsense", "RealSense"), ("k4a", "Azure Kinect"),
                                              ("freenect", "Kinect v1")])
def test_no_device_is_a_clear_error(kind, looked_for):
    """Without hardware: a non-zero exit and a message naming the device kind and what was enumerated."""
    r = _sensor("--device", kind, "-e", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode != 0
    assert looked_for in r.stderr and "found" in r.stderr, r.stderr[-2000:]


def test_truncated_realsense_recording_fails_clearly(tmp_path):
    """A .db3 cut in half: a non-zero exit naming the file."""
    path = tmp_path / "cut.db3"
    recordings.write_realsense(path, _Frames(20), SMALL)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    r = _sensor("--device", "realsense", "--playback", str(path), "-e", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode != 0
    assert "bad recording" in r.stderr and str(path) in r.stderr, r.stderr[-2000:]


def test_garbage_k4a_recording_fails_clearly(tmp_path):
    """Bytes that are not Matroska: a non-zero exit naming the file."""
    path = tmp_path / "noise.mkv"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    r = _sensor("--device", "k4a", "--playback", str(path), "-e", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode != 0
    assert "bad recording" in r.stderr and str(path) in r.stderr, r.stderr[-2000:]


def test_truncated_fakenect_dump_fails_clearly(tmp_path):
    """A depth frame file cut short: a non-zero exit naming that file (before fakenect would abort)."""
    dump = tmp_path / "dump"
    recordings.write_fakenect(dump, _Frames(3, (480, 640)))
    victim = sorted(dump.glob("d-*.pgm"))[1]
    victim.write_bytes(victim.read_bytes()[:1000])
    r = _sensor("--device", "freenect", "--playback", str(dump), "-e", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode != 0
    assert "bad recording" in r.stderr and victim.name in r.stderr, r.stderr[-2000:]


def test_missing_recording_fails_clearly(tmp_path):
    """A path that does not exist: a non-zero exit naming it."""
    r = _sensor("--device", "realsense", "--playback", str(tmp_path / "none.db3"), "-e", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode != 0 and "none.db3" in r.stderr


class _FlakyDevice:
    """Stands in for a live camera that is unplugged after 5 frames and comes back on the third reopen."""

    def __init__(self):
        self.opens = 0
        self.frame = 0

    def open(self):
        self.opens += 1
        if self.opens in (2, 3):
            raise DeviceNotFound("no camera found (unplugged)")
        return self

    def read(self):
        self.frame += 1
        if self.frame == 6:
            raise DeviceLost("no frames for 1 s")
        if self.frame > 12:
            return None
        return Capture(self.frame, self.frame * 33_000_000, np.full((120, 160), 2000, np.uint16),
                       SMALL.intrinsics)

    def close(self):
        pass


def test_lost_device_reconnects_with_backoff_and_logs_once(caplog):
    """Unplugged mid-run: one warning, reopened with backoff, publishing resumes with the device's frame numbers."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    listener_cfg = ZenohConfig(mode="peer", listen=[endpoint], multicast_scouting=False)
    dev = _FlakyDevice()
    got, lock = [], threading.Lock()
    s = client_session(endpoint)  # connects once the host's session listens

    def on_depth(sample):
        with lock:
            got.append(messages.decode(sample.payload.to_bytes())["seq"])

    sub = s.declare_subscriber("teleop/sensor/cam0/depth", on_depth)
    stop = threading.Event()

    class NoPose:
        def bodies(self, cap):
            return []

        def close(self):
            pass

    try:
        with caplog.at_level(logging.INFO, logger="teleopd.sensor"):
            rc = run_host(dev.open, "cam0", listener_cfg, live=True, fps=30, stop=stop, skeletonizer=NoPose())
    finally:
        sub.undeclare()
        s.close()
    assert rc == 0
    lost = [r for r in caplog.records if "device lost" in r.getMessage()]
    back = [r for r in caplog.records if "device back" in r.getMessage()]
    assert len(lost) == 1 and len(back) == 1
    assert dev.opens == 4  # the first open, two failed reopens, the successful one
    with lock:
        assert set(got) >= set(range(7, 13)), f"frames after the reconnect are missing: {got}"

"""`teleopd watch`: a remote debugging view that decodes and summarizes live messages."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from teleopd import messages
from teleopd.sim.stick import depth, skeleton

from .conftest import ROOT, client_session, free_port

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)


def test_watch_prints_decoded_summaries_and_flags_invalid_payloads():
    """`teleopd watch` prints one summary per message and flags a payload that does not decode."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    watch = subprocess.Popen(
        [sys.executable, "-m", "teleopd", "watch", "teleop/**", "--seconds", "8", "-l", endpoint],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    s = client_session(endpoint)
    try:
        deadline = time.monotonic() + 6
        while time.monotonic() < deadline and watch.poll() is None:
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(1)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(1)))
            s.put("teleop/sensor/kinect0/skeleton", b"\x00garbage")
            time.sleep(0.2)
        out, err = watch.communicate(timeout=20)
    finally:
        s.close()
    assert watch.returncode == 0, err
    depth_lines = [line for line in out.splitlines() if "DepthFrame" in line]
    assert depth_lines and "640x480 valid=100%" in depth_lines[0]
    assert len(depth_lines[0]) < 400, "depth frames are summarized, not dumped"
    assert any("SkeletonFrame" in line and "hand_right" in line for line in out.splitlines())
    assert any("INVALID (not_msgpack)" in line for line in out.splitlines())

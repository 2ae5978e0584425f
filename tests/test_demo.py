"""`teleopd demo`: everything starts on loopback, the summary shows the pipeline working, everything stops."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from .conftest import ROOT


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if text.encode() in (entry / "cmdline").read_bytes():
                    pids.append(int(entry.name))
            except OSError:
                pass
    return pids


def test_demo_runs_and_stops_cleanly(tmp_path):
    out = subprocess.run([sys.executable, "-m", "teleopd", "demo", "--seconds", "15", "--logdir", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=180)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    text = out.stdout
    endpoint = re.search(r"zenoh\s+(tcp/127\.0\.0\.1:\d+)", text).group(1)
    final = text[text.rindex("teleopd demo "):]  # the last summary, printed after --seconds
    frames = re.search(r"processed\s+(\d+)", final)
    assert frames and int(frames.group(1)) > 0, final
    assert re.search(r"arm\s+state (tracking|no_user|paused|hold)", final), final
    assert "joints" in final and "latency  e2e" in final
    # The simulated arm needs the daemon's URDF first, which a loaded machine may serve late in a 15 s run.
    # It is stopped last, ~2 s after the final summary: with more than 4 s of RobotStates (50 Hz), the
    # summary must have shown them.
    published = re.search(r"(\d+) RobotStates", (tmp_path / "robot.log").read_text())  # logged when it stops
    if published and int(published.group(1)) > 200:
        assert re.search(r"measured \(mujoco, ok", final), final
    if (ROOT / "teleopd" / "dashboard").is_dir():
        assert re.search(r"dashboard http://127\.0\.0\.1:\d+/", final)
    for name in ("daemon", "sim", "dashboard", "robot"):
        if (tmp_path / f"{name}.log").exists():
            assert re.search(rf"stopped {name} in [\d.]+s \(exit 0\)", text), text[-2000:]
    # Children terminated: nothing still runs with the demo's endpoint.
    assert _processes_mentioning(endpoint) == []


def test_ctrl_c_stops_everything(tmp_path):
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "teleopd", "demo", "--no-dashboard", "--logdir", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while "ready:" not in ((tmp_path / "daemon.log").read_text() if (tmp_path / "daemon.log").exists() else ""):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read() if proc.poll() else "timeout"
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)  # what Ctrl-C delivers to the demo (children are in their own sessions)
        text, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, text[-3000:]
    assert "stopped daemon in" in text
    endpoint = re.search(r"zenoh\s+(tcp/127\.0\.0\.1:\d+)", text).group(1)
    assert _processes_mentioning(endpoint) == []

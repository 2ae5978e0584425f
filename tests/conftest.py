"""Shared fixtures: real Zenoh sessions on loopback and the real daemon as a subprocess."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from teleopd import loopback, messages
from teleopd.loopback import free_port, open_session  # noqa: F401 (free_port: the test modules take it from here)

ROOT = Path(__file__).resolve().parents[1]


def client_session(endpoint: str) -> zenoh.Session:
    """A test peer that connects to `endpoint` only (no scouting, fast reconnects)."""
    return open_session(connect=endpoint)


class DaemonProcess(loopback.DaemonProcess):
    """`teleopd run` in a subprocess from the repository root, listening on a free loopback port."""

    def __init__(self, tmp_path: Path, config_text: str = "", extra_args: list[str] | None = None):
        super().__init__(tmp_path, config_text, extra_args, cwd=ROOT)


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 10.0) -> None:
    """Signal a child and wait for it; kill it if it has not exited within `timeout`."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_sim(scenario: str, seed: int, endpoint: str, timeout: float, profile: str = "kinect_v1") -> None:
    """Play one simulator scenario to the end into `endpoint` (`teleopd sim` as a subprocess)."""
    sim = subprocess.run(
        [sys.executable, "-m", "teleopd", "sim", "--scenario", scenario, "--seed", str(seed),
         "--sensor-profile", profile, "-e", endpoint, "--log-level", "warning"],
        cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert sim.returncode == 0, sim.stderr


def wait_for(predicate, timeout: float = 20.0, what: str = "condition"):
    """Poll until predicate() is truthy and return it (a bound on waiting, not a timing assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def query_one(session: zenoh.Session, selector: str, timeout: float = 5.0) -> dict:
    """Query a teleop queryable and decode its single reply."""
    for reply in session.get(selector, timeout=timeout):
        if reply.ok is not None:
            return messages.decode(reply.ok.payload.to_bytes())
    raise AssertionError(f"no reply on {selector}")


@pytest.fixture
def daemon(tmp_path):
    """Factory: start a daemon with a config text; always stopped at teardown."""
    started: list[DaemonProcess] = []

    def start(config_text: str = "", extra_args: list[str] | None = None) -> DaemonProcess:
        d = DaemonProcess(tmp_path, config_text, extra_args)
        started.append(d)
        return d

    yield start
    for d in started:
        if d.proc.poll() is None:
            d.stop(signal.SIGKILL)

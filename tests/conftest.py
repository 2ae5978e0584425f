"""Shared fixtures: real Zenoh sessions on loopback and the real daemon as a subprocess."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from teleopd import messages

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port free right now on loopback (the OS picks it; no fixed ports)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client_session(endpoint: str) -> zenoh.Session:
    """A test peer that connects to `endpoint` only (no scouting)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Reconnect quickly when the daemon restarts its session (reload, router restart tests).
    conf.insert_json5("connect/retry", '{"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 1.5}')
    return zenoh.open(conf)


class DaemonProcess:
    """`teleopd run` in a subprocess, listening on a free loopback port."""

    def __init__(self, tmp_path: Path, config_text: str = "", extra_args: list[str] | None = None):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.config = tmp_path / "teleopd.toml"
        self.config.write_text(config_text)
        self.log = tmp_path / "daemon.log"
        args = [sys.executable, "-m", "teleopd", "run", "--config", str(self.config), "-l", self.endpoint,
                *(extra_args or [])]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self._log_file = open(self.log, "w")
        self.proc = subprocess.Popen(args, stdout=self._log_file, stderr=subprocess.STDOUT, env=env, cwd=ROOT)

    def wait_ready(self, session: zenoh.Session, daemon_id: str = "teleopd0", timeout: float = 60.0) -> None:
        """Until the daemon's liveliness token is visible (models and URDF are loaded by then)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"daemon exited with {self.proc.returncode}:\n{self.log.read_text()}")
            replies = list(session.liveliness().get(f"teleop/daemon/{daemon_id}", timeout=1.0))
            if any(r.ok is not None for r in replies):
                return
            time.sleep(0.1)
        raise AssertionError(f"daemon not ready after {timeout}s:\n{self.log.read_text()}")

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> float:
        """Signal the daemon and return how long it took to exit."""
        t0 = time.monotonic()
        self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._log_file.close()
        return time.monotonic() - t0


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

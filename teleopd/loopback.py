"""Loopback plumbing shared by the demo, the tests and the tools: free ports, sessions, `teleopd` children."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import zenoh

__all__ = ["Child", "DaemonProcess", "free_port", "loopback_endpoint", "open_session", "session_config"]

# Reconnect quickly when the far end restarts its session (daemon reloads, router restarts).
_FAST_RETRY = '{"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 1.5}'


def free_port() -> int:
    """A TCP port free on loopback right now (the OS picks it: nothing fixed that could collide)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_endpoint(scheme: str = "tcp") -> str:
    """A Zenoh endpoint on a free loopback port, e.g. `tcp/127.0.0.1:40123`."""
    return f"{scheme}/127.0.0.1:{free_port()}"


def session_config(connect: list[str] | str | None = None, listen: list[str] | str | None = None,
                   mode: str = "peer", config_file: str | Path | None = None,
                   shared_memory: bool = True) -> zenoh.Config:
    """A Zenoh config on explicit endpoints only: no multicast scouting, fast reconnects."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect] if isinstance(connect, str) else connect))
        conf.insert_json5("connect/retry", _FAST_RETRY)
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen] if isinstance(listen, str) else listen))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(shared_memory))
    return conf


def open_session(connect: list[str] | str | None = None, listen: list[str] | str | None = None,
                 mode: str = "peer", config_file: str | Path | None = None,
                 shared_memory: bool = True) -> zenoh.Session:
    """Open a session built by `session_config`."""
    return zenoh.open(session_config(connect, listen, mode, config_file, shared_memory))


class Child:
    """One `teleopd ...` subprocess (optionally in a network namespace) with its output in a log file."""

    def __init__(self, args: list[str], log: Path, *, netns: str | None = None, cwd: Path | None = None,
                 env: dict[str, str] | None = None, own_group: bool = False):
        self.log = Path(log)
        self._log_file = open(self.log, "w")
        argv = [sys.executable, "-m", "teleopd", *args]
        if netns:
            argv = ["ip", "netns", "exec", netns, *argv]
        # own_group: the terminal's Ctrl-C reaches only the parent, which stops its children in order.
        self.proc = subprocess.Popen(argv, stdout=self._log_file, stderr=subprocess.STDOUT, cwd=cwd,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                                     start_new_session=own_group)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> float:
        """Signal the child (SIGKILL after `timeout`) and return the seconds it took to exit."""
        t0 = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log_file.close()
        return time.monotonic() - t0

    def kill(self) -> None:
        """SIGKILL at once, no clean shutdown."""
        self.stop(signal.SIGKILL)

    def tail(self, lines: int = 15) -> str:
        """The last lines of its log."""
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


class DaemonProcess(Child):
    """`teleopd run --config FILE` as a child; by default it also listens on a free loopback endpoint."""

    def __init__(self, workdir: Path, config_text: str = "", extra_args: list[str] | None = None, *,
                 listen: bool = True, netns: str | None = None, name: str = "daemon",
                 env: dict[str, str] | None = None, cwd: Path | None = None):
        workdir = Path(workdir)
        self.config = workdir / f"{name}.toml" if name != "daemon" else workdir / "teleopd.toml"
        self.config.write_text(config_text)
        self.endpoint = loopback_endpoint() if listen else ""
        args = ["run", "--config", str(self.config), *(["-l", self.endpoint] if listen else []), *(extra_args or [])]
        super().__init__(args, workdir / f"{name}.log", netns=netns, cwd=cwd, env=env)

    def wait_ready(self, session: zenoh.Session, daemon_id: str = "teleopd0", timeout: float = 60.0,
                   prefix: str = "teleop", models: bool = True) -> None:
        """Until the daemon's liveliness token is visible and, with `models`, its Status says every binding's
        recognition models are loaded (lazy_recognition loads them after READY): frames sent from then on
        meet the same stages whatever the start-up took."""
        from . import messages

        deadline = time.monotonic() + timeout
        token = False
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"daemon exited with {self.proc.returncode}:\n{self.log.read_text()}")
            if not token:
                token = any(r.ok is not None
                            for r in session.liveliness().get(f"{prefix}/daemon/{daemon_id}", timeout=1.0))
            if token and not models:
                return
            if token:
                for reply in session.get(f"{prefix}/daemon/{daemon_id}/status", timeout=2.0):
                    if reply.ok is not None and all(b.get("recognition_models", "loaded") == "loaded" for b in
                                                    messages.decode(reply.ok.payload.to_bytes())["bindings"]):
                        return
            time.sleep(0.1)
        raise AssertionError(f"daemon not ready after {timeout}s:\n{self.log.read_text()}")

"""The daemon as a systemd service: notify protocol, watchdog, SIGHUP reload, SIGTERM, log lines."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from teleopd import logs
from teleopd.config import Config, from_dict
from teleopd.service import Notifier, config_changes

from .conftest import ROOT, client_session, free_port

# The hand model (shipped) loads before READY=1; the gesture stage is off so the test needs no other weights.
BINDING = "[[bindings]]\n[bindings.gesture]\nenabled = false\n"


class NotifySocket:
    """What systemd listens on: a datagram socket; collects every message the daemon sends."""

    def __init__(self, path: Path):
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.2)
        self.messages: list[dict[str, str]] = []

    def collect(self, until, timeout: float = 30.0) -> list[dict[str, str]]:
        """Receive until `until(messages)` holds."""
        deadline = time.monotonic() + timeout
        while not until(self.messages):
            if time.monotonic() > deadline:
                raise AssertionError(f"notify messages never satisfied the condition: {self.messages}")
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            self.messages.append(dict(line.split("=", 1) for line in data.decode().splitlines()))
        return self.messages

    def count(self, key: str) -> int:
        return sum(key in m for m in self.messages)

    def close(self) -> None:
        self.sock.close()


def test_without_notify_socket_nothing_is_sent():
    """Without $NOTIFY_SOCKET the notifier is off and sends nothing."""
    n = Notifier(env={})
    assert not n.enabled and n.watchdog_s == 0
    assert not n.ready("x") and not n.watchdog() and not n.stopping()


def test_abstract_socket_and_watchdog_pid():
    """READY reaches an abstract notify socket; a watchdog meant for another PID is not fed."""
    name = f"teleopd-test-{os.getpid()}"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(b"\0" + name.encode())
    try:
        n = Notifier(env={"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "3000000", "WATCHDOG_PID": str(os.getpid())})
        assert n.enabled and n.watchdog_s == 3.0
        assert n.ready("hello")
        assert server.recv(100) == b"READY=1\nSTATUS=hello"
        n.close()
    finally:
        server.close()
    # The watchdog was meant for another process (WATCHDOG_PID): this one must not feed it.
    assert Notifier(env={"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "1"}).watchdog_s == 0
    # A vanished socket is not fatal.
    gone = Notifier(env={"NOTIFY_SOCKET": "@" + name + "-gone"})
    assert gone.enabled and not gone.ready()


def test_a_listener_that_stops_reading_never_blocks_the_sender(tmp_path):
    """Once the notify socket's queue is full, sends fail at once instead of blocking the event loop."""
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(str(tmp_path / "notify"))
    try:
        n = Notifier(env={"NOTIFY_SOCKET": str(tmp_path / "notify")})
        results: list[bool] = []
        # Far more than a datagram queue holds; in a thread so that a blocking send fails the test, not hangs it.
        sender = threading.Thread(target=lambda: results.extend(n.status("x" * 200) for _ in range(10_000)),
                                  daemon=True)
        sender.start()
        sender.join(timeout=60)
        assert not sender.is_alive(), "a send blocked on the full notify socket"
        assert results[0] and not results[-1]
        assert listener.recv(4096) == b"STATUS=" + b"x" * 200
        assert n.watchdog()  # room again after one was read
    finally:
        listener.close()


def test_config_changes_name_the_keys():
    """config_changes names each changed key by its dotted path, and nothing for equal configs."""
    old = Config()
    new = from_dict({"status_period_s": 2.0, "bindings": [{"safety": {"hold_after_ms": 300.0}}]})
    assert config_changes(old, new) == ["bindings[0].safety.hold_after_ms", "status_period_s"]
    assert config_changes(old, Config()) == []


def test_repeat_filter_limits_floods_and_reports_the_count():
    """A flood of one warning is held back within the window and its count reported after; info lines never are."""
    clock = [0.0]
    f = logs.RepeatFilter(window_s=5.0, clock=lambda: clock[0])

    def rec(msg: str, *args) -> logging.LogRecord:
        return logging.LogRecord("teleopd.bus", logging.WARNING, __file__, 1, msg, args, None)

    assert f.filter(rec("rejected message on %s", "a"))
    assert not any(f.filter(rec("rejected message on %s", "b")) for _ in range(99))
    assert f.filter(rec("another event"))  # a different event is not held back by the flood
    info = logging.LogRecord("teleopd", logging.INFO, __file__, 1, "ready: %s", ("x",), None)
    assert all(f.filter(info) for _ in range(3))  # info lines (lifecycle) are never limited
    clock[0] = 5.1
    r = rec("rejected message on %s", "c")
    assert f.filter(r)
    assert "repeated=99" in r.getMessage()


@pytest.mark.slow
def test_notify_watchdog_reload_and_stop(tmp_path):
    """Under a notify socket the daemon sends READY, feeds the watchdog, reloads on SIGHUP and stops on SIGTERM."""
    notify = NotifySocket(tmp_path / "notify")
    config = tmp_path / "teleopd.toml"
    config.write_text("status_period_s = 1.0\n" + BINDING)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "daemon.log"
    env = {**os.environ, "NOTIFY_SOCKET": str(notify.path), "WATCHDOG_USEC": "400000", "PYTHONUNBUFFERED": "1"}
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "teleopd", "run", "-c", str(config), "-l", endpoint],
                                stdout=out, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    s = None
    try:
        msgs = notify.collect(lambda m: any("READY" in x for x in m), timeout=60)
        ready = next(x for x in msgs if "READY" in x)
        assert ready["READY"] == "1" and "kinect0->arm0" in ready["STATUS"]
        # READY=1 means serving: a client connecting now finds the liveliness token at once.
        s = client_session(endpoint)
        assert any(r.ok is not None for r in s.liveliness().get("teleop/daemon/teleopd0", timeout=5.0))
        # The watchdog is fed from the event loop at half of WATCHDOG_USEC, repeatedly.
        notify.collect(lambda m: sum("WATCHDOG" in x for x in m) >= 5)

        # SIGHUP with a bad file: rejected, the running config stays, the daemon keeps serving.
        config.write_text("status_period_s = 'soon'\n" + BINDING)
        proc.send_signal(signal.SIGHUP)
        _wait_log(log, "reload rejected")
        assert "status_period_s" in log.read_text()
        assert _served_config(s)["status_period_s"] == 1.0
        assert notify.count("RELOADING") == 0

        # SIGHUP with a good change: RELOADING=1, then READY=1 again with the new config in effect.
        config.write_text("status_period_s = 0.5\n" + BINDING)
        proc.send_signal(signal.SIGHUP)
        notify.collect(lambda m: any("RELOADING" in x for x in m) and sum("READY" in x for x in m) >= 2)
        reloading = next(x for x in notify.messages if "RELOADING" in x)
        assert int(reloading["MONOTONIC_USEC"]) > 0
        _wait_served(s, "status_period_s", 0.5)
        assert "reload: 1 change(s): status_period_s" in log.read_text()
        # The reloaded models are the recognition process's again: none was loaded into the daemon to check it.
        assert "onnxruntime" not in Path(f"/proc/{proc.pid}/maps").read_text()

        # SIGHUP with the same file again: nothing restarts.
        proc.send_signal(signal.SIGHUP)
        _wait_log(log, "config unchanged")

        # SIGHUP with a file that passes the checks but cannot start (no such URDF): refused before the
        # running session is touched, so the connected client is served the running config throughout.
        good = config.read_text()
        config.write_text("status_period_s = 2.0\n" + BINDING + '[bindings.robot]\nurdf = "/nonexistent/arm.urdf"\n')
        reloadings = notify.count("RELOADING")
        proc.send_signal(signal.SIGHUP)
        _wait_log(log, "the new config cannot start")
        assert "/nonexistent/arm.urdf" in log.read_text()
        assert _served_config(s)["status_period_s"] == 0.5
        assert notify.count("RELOADING") == reloadings
        assert proc.poll() is None

        # SIGHUP with hand settings the model was not trained with: refused from the weights' header.
        config.write_text(good + "[bindings.hand]\nthreshold_mm = 123.0\n")
        proc.send_signal(signal.SIGHUP)
        _wait_log(log, "hand.threshold_mm is 123")
        assert _served_config(s)["bindings"][0]["hand"]["threshold_mm"] == 150.0
        assert proc.poll() is None
        config.write_text(good)

        # SIGTERM: STOPPING=1, clean exit, token gone.
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
        elapsed = time.monotonic() - t0
        print(f"SIGTERM to exit: {elapsed:.3f} s")
        assert proc.returncode == 0, log.read_text()
        notify.collect(lambda m: any("STOPPING" in x for x in m), timeout=5)
        assert not [r for r in s.liveliness().get("teleop/daemon/teleopd0", timeout=1.0) if r.ok is not None]
        # Log lines: one per event, level and logger named, no stray multi-line output.
        for line in log.read_text().splitlines():
            assert " INFO " in line or " WARNING " in line or " ERROR " in line or " DEBUG " in line, line
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if s is not None:
            s.close()
        notify.close()


@pytest.mark.slow
def test_reload_that_fails_while_starting_goes_back_to_the_running_config(tmp_path):
    """The new config loads but its Zenoh session cannot open (listen port taken): the old one serves again."""
    notify = NotifySocket(tmp_path / "notify")
    config = tmp_path / "teleopd.toml"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    good = f'status_period_s = 1.0\n[zenoh]\nlisten = ["{endpoint}"]\n' + BINDING
    config.write_text(good)
    log = tmp_path / "daemon.log"
    env = {**os.environ, "NOTIFY_SOCKET": str(notify.path), "PYTHONUNBUFFERED": "1"}
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "teleopd", "run", "-c", str(config)],
                                stdout=out, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    s = None
    try:
        notify.collect(lambda m: any("READY" in x for x in m), timeout=60)
        config.write_text(good.replace("status_period_s = 1.0", "status_period_s = 2.0")
                          .replace(f'"{endpoint}"', f'"tcp/127.0.0.1:{taken.getsockname()[1]}"'))
        proc.send_signal(signal.SIGHUP)
        _wait_log(log, "going back to the previous config", timeout=60)
        assert "Address already in use" in log.read_text()
        notify.collect(lambda m: sum("READY" in x for x in m) >= 2, timeout=60)
        assert notify.count("RELOADING") == 1 and proc.poll() is None
        s = client_session(endpoint)  # a fresh peer (see deploy/README.md on reconnecting through restarts)
        _wait_served(s, "status_period_s", 1.0)
        assert _served_config(s)["zenoh"]["listen"] == [endpoint]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if s is not None:
            s.close()
        taken.close()
        notify.close()
    assert proc.returncode == 0, log.read_text()


@pytest.mark.slow
def test_journald_format_uses_priority_prefix(tmp_path):
    """Under journald ($JOURNAL_STREAM matching stderr) lines carry <N> priorities and no own timestamp."""
    out = tmp_path / "err"
    code = (
        "import logging, os, sys; st = os.fstat(2); os.environ['JOURNAL_STREAM'] = f'{st.st_dev}:{st.st_ino}';"
        "from teleopd import logs; logs.setup('info');"
        "logging.getLogger('teleopd').warning('hold: input_age_ms=%d', 250)"
    )
    with open(out, "w") as f:
        subprocess.run([sys.executable, "-c", code], stderr=f, check=True, cwd=ROOT)
    assert out.read_text().strip() == "<4>WARNING teleopd: hold: input_age_ms=250"


def _served_config(session) -> dict:
    for reply in session.get("teleop/daemon/teleopd0/config", timeout=5.0):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return {}


def _wait_served(session, key: str, value, timeout: float = 20.0) -> None:
    """Until the config queryable serves `value` (the client reconnects to the reopened session first)."""
    deadline = time.monotonic() + timeout
    while (served := _served_config(session).get(key)) != value:
        assert time.monotonic() < deadline, f"config never served {key}={value!r} (last: {served!r})"
        time.sleep(0.2)


def _wait_log(path: Path, text: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while text not in path.read_text():
        if time.monotonic() > deadline:
            raise AssertionError(f"{text!r} never logged:\n{path.read_text()}")
        time.sleep(0.05)


@pytest.fixture(autouse=True)
def _no_leaked_notify_env(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)

"""Helpers for tests of the shipped deployment files: routers as subprocesses, deploy/zenoh configs made local."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import zenoh

from teleopd import loopback
from teleopd.loopback import free_port

from .conftest import ROOT

ZENOH_DIR = ROOT / "deploy" / "zenoh"
CERTS_IN_FILES = "/etc/teleopd/zenoh/certs/"


def make_certs(out: Path) -> Path:
    """The shipped make-certs.sh, for a router on 127.0.0.1."""
    if shutil.which("openssl") is None:
        import pytest

        pytest.skip("openssl CLI not installed: cannot make test certificates")
    subprocess.run(["sh", str(ZENOH_DIR / "make-certs.sh"), str(out), "IP:127.0.0.1", "DNS:localhost"],
                   check=True, capture_output=True)
    return out


def local_config(name: str, tmp: Path, *, endpoint: str, certs: Path | None = None, role: str = "",
                 credentials: Path | None = None, user: str = "", password: str = "") -> Path:
    """A shipped deploy/zenoh file with its paths, endpoint and identity pointed at this test's."""
    text = (ZENOH_DIR / name).read_text()
    if certs is not None:
        text = text.replace(CERTS_IN_FILES, f"{certs}/")
        if role:
            text = text.replace(f"{certs}/node.pem", f"{certs}/{role}.pem").replace(f"{certs}/node.key", f"{certs}/{role}.key")
    if credentials is not None:
        text = text.replace("/etc/teleopd/zenoh/credentials.txt", str(credentials))
    if user:
        text = text.replace('user: "daemon", password: "change-me-daemon"',
                            f"user: {json.dumps(user)}, password: {json.dumps(password)}")
    for shipped in ("tls/0.0.0.0:7447", "tls/router.cell3.lan:7447", "tcp/0.0.0.0:7447"):
        text = text.replace(shipped, endpoint)
    out = tmp / f"{role or user or 'router'}-{name}"
    out.write_text(text)
    return out


def open_node(config_file: Path | None = None, *, connect: str | None = None, mode: str = "client",
              timeout_ms: int = 3000) -> zenoh.Session:
    """A session from a config file that gives up (raises) if it cannot connect, instead of retrying forever."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/timeout_ms", str(timeout_ms))
    conf.insert_json5("connect/exit_on_failure", "true")
    return zenoh.open(conf)


def cannot_connect(config_file: Path | None = None, **kw) -> bool:
    """True when a session from this config is refused."""
    try:
        s = open_node(config_file, **kw)
    except zenoh.ZError:
        return True
    s.close()
    return False


class RouterProcess(loopback.Child):
    """`teleopd router -c FILE` in a subprocess; ready once it logs its zid."""

    def __init__(self, tmp: Path, config_file: Path, extra: list[str] | None = None, netns: str | None = None):
        super().__init__(["router", "-c", str(config_file), *(extra or [])], tmp / f"router-{config_file.stem}.log",
                         netns=netns, cwd=ROOT)

    def wait_ready(self, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"router exited with {self.proc.returncode}:\n{self.log.read_text()}")
            if "router ready" in self.log.read_text():
                return
            time.sleep(0.05)
        raise AssertionError(f"router not ready after {timeout}s:\n{self.log.read_text()}")


def tls_endpoint() -> str:
    return f"tls/127.0.0.1:{free_port()}"


def wait_for(predicate, timeout: float = 20.0, what: str = "condition"):
    """Poll until predicate() is truthy and return it (a bound on waiting, not a timing assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class ConfiguredDaemon(loopback.DaemonProcess):
    """`teleopd run` with only its config file deciding the Zenoh side (no loopback listen endpoint added)."""

    def __init__(self, tmp: Path, config_text: str, netns: str | None = None, name: str = "daemon"):
        super().__init__(tmp, config_text, listen=False, netns=netns, name=name, cwd=ROOT)

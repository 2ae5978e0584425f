"""Sensor host, daemon host and dashboard host in separate network namespaces, joined only through a router.

    [sensor ns] --veth-- [router ns: teleopd router] --veth-- [daemon ns: teleopd run]
                                  |
                                veth
                                  |
                          [dashboard ns: observer]

No IP routing between the hosts: everything passes through the Zenoh router, as on a cell network where the
router is the only meeting point. Commands flow end to end; cutting the sensor's link (ip link set down)
puts the arm in `hold`; restoring it resumes tracking.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import ROOT
from .deploy_helpers import ConfiguredDaemon, RouterProcess, local_config

HOLD_AFTER_MS = 200.0  # the daemon's safety.hold_after_ms in this test (the shipped default)
HOSTS = ("sensor", "daemon", "dash")


def _netns_unavailable() -> str | None:
    if sys.platform != "linux":
        return "network namespaces are Linux-only"
    if os.geteuid() != 0:
        return "needs root to create network namespaces (ip netns add)"
    if shutil.which("ip") is None:
        return "iproute2 `ip` is not installed"
    probe = f"tpdprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace here: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    r = subprocess.run(["ip", "link", "add", f"tpdp{os.getpid() % 10000}a", "type", "veth", "peer", "name",
                        f"tpdp{os.getpid() % 10000}b"], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create veth links here: {r.stderr.strip()}"
    subprocess.run(["ip", "link", "del", f"tpdp{os.getpid() % 10000}a"], capture_output=True)
    return None


_REASON = _netns_unavailable()
pytestmark = pytest.mark.skipif(_REASON is not None, reason=f"multi-host test skipped: {_REASON}")


def sh(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True)


class Cell:
    """Four namespaces: the router in the middle, one /30 link to each host."""

    def __init__(self):
        tag = f"tpd{os.getpid() % 100000}"
        self.ns = {h: f"{tag}{h}" for h in (*HOSTS, "router")}
        self.links: dict[str, tuple[str, str]] = {}
        self.router_ip: dict[str, str] = {}
        for h in self.ns.values():
            sh("ip", "netns", "add", h)
            sh("ip", "-n", h, "link", "set", "lo", "up")
        for i, host in enumerate(HOSTS, start=1):
            host_if, router_if = f"{tag[:9]}h{i}", f"{tag[:9]}r{i}"
            sh("ip", "link", "add", host_if, "netns", self.ns[host], "type", "veth", "peer", "name", router_if,
               "netns", self.ns["router"])
            sh("ip", "-n", self.ns[host], "addr", "add", f"10.231.{i}.1/30", "dev", host_if)
            sh("ip", "-n", self.ns["router"], "addr", "add", f"10.231.{i}.2/30", "dev", router_if)
            sh("ip", "-n", self.ns[host], "link", "set", host_if, "up")
            sh("ip", "-n", self.ns["router"], "link", "set", router_if, "up")
            self.links[host] = (host_if, router_if)
            self.router_ip[host] = f"10.231.{i}.2"

    def endpoint(self, host: str) -> str:
        return f"tcp/{self.router_ip[host]}:7447"

    def set_link(self, host: str, up: bool) -> None:
        sh("ip", "-n", self.ns[host], "link", "set", self.links[host][0], "up" if up else "down")

    def close(self) -> None:
        for h in self.ns.values():  # deleting a namespace deletes its veth ends
            subprocess.run(["ip", "netns", "del", h], capture_output=True)


class NsProcess:
    """A test node (`python -m tests.netns_nodes ROLE ENDPOINT`) inside a namespace, stdout as JSON lines."""

    def __init__(self, ns: str, role: str, endpoint: str, log: Path):
        self.log = log
        self._file = open(log, "w")
        self.proc = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "tests.netns_nodes", role,
                                      endpoint], stdout=self._file, stderr=subprocess.STDOUT, cwd=ROOT,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def events(self, kind: str | None = None) -> list[dict]:
        out = []
        for line in self.log.read_text().splitlines():
            if line.startswith("{"):
                event = json.loads(line)
                if kind is None or event["kind"] == kind:
                    out.append(event)
        return out

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._file.close()


def wait_until(predicate, timeout: float, what: str, procs=()):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for p in procs:
            if p.proc.poll() is not None:
                raise AssertionError(f"{p.log.name} exited with {p.proc.returncode}:\n{p.log.read_text()[-3000:]}")
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


DAEMON_TOML = """
[zenoh]
mode = "client"
connect = ["{endpoint}"]

[[bindings]]
sensor_id = "kinect0"
robot_id = "arm0"
# Skeleton-driven: no model weights needed, the test is about the network and the hold logic.
[bindings.hand]
enabled = false
[bindings.gesture]
enabled = false
[bindings.safety]
hold_after_ms = {hold}
"""


def test_commands_flow_hold_on_cut_and_resume(tmp_path):
    cell = Cell()
    procs: list = []
    try:
        router_conf = local_config("router.json5", tmp_path, endpoint="tcp/0.0.0.0:7447")
        router = RouterProcess(tmp_path, router_conf, netns=cell.ns["router"])
        procs.append(router)
        router.wait_ready()
        daemon = ConfiguredDaemon(tmp_path, DAEMON_TOML.format(endpoint=cell.endpoint("daemon"), hold=HOLD_AFTER_MS),
                                  netns=cell.ns["daemon"])
        procs.append(daemon)
        observer = NsProcess(cell.ns["dash"], "observe", cell.endpoint("dash"), tmp_path / "observer.log")
        procs.append(observer)
        wait_until(lambda: observer.events("ready"), 30, "the dashboard host's observer", [observer])
        wait_until(lambda: observer.events("status"), 90, "Status from the daemon host at the dashboard host",
                   [observer, daemon])
        sensor = NsProcess(cell.ns["sensor"], "sensor", cell.endpoint("sensor"), tmp_path / "sensor.log")
        procs.append(sensor)

        # 1. End to end: sensor host -> router -> daemon host -> router -> dashboard host.
        flowing = wait_until(lambda: [s for s in observer.events("status") if s["processed"] >= 30], 60,
                             "frames processed by the daemon", [observer, daemon, sensor])
        arm_wired = flowing[-1]["state"] is not None  # Status carries the arm state once the arm stage runs
        if arm_wired:
            wait_until(lambda: any(j["state"] == "tracking" for j in observer.events("joints")), 60,
                       "JointCommands in state tracking at the dashboard host", [observer, daemon])

        # 2. Cut the sensor's link: input goes stale, the arm holds.
        n_status = len(observer.events("status"))
        n_joints = len(observer.events("joints"))
        t_cut = time.monotonic()
        cell.set_link("sensor", up=False)
        stale = wait_until(lambda: [s for s in observer.events("status")[n_status:]
                                    if s["input_age_ms"] is not None and s["input_age_ms"] > HOLD_AFTER_MS], 30,
                           "Status reporting stale input after the cut", [observer, daemon])
        frozen_in = stale[0]["skeletons_in"]
        hold_after_cut_s = None
        if arm_wired:
            holds = wait_until(lambda: [j for j in observer.events("joints")[n_joints:] if j["state"] == "hold"], 30,
                               "JointCommand state hold after the cut", [observer, daemon])
            hold_after_cut_s = holds[0]["t"] - t_cut
            assert stale[-1]["state"] in ("hold", None) or any(
                s["state"] == "hold" for s in observer.events("status")[n_status:])
        time.sleep(1.0)  # stay cut a moment: no frame may arrive while the link is down
        assert observer.events("status")[-1]["skeletons_in"] == frozen_in

        # 3. Restore: frames flow again and the arm resumes.
        n_status = len(observer.events("status"))
        n_joints = len(observer.events("joints"))
        t_up = time.monotonic()
        cell.set_link("sensor", up=True)
        resumed = wait_until(lambda: [s for s in observer.events("status")[n_status:]
                                      if s["skeletons_in"] > frozen_in and s["input_age_ms"] is not None
                                      and s["input_age_ms"] < HOLD_AFTER_MS], 60,
                             "frames flowing again after the link is restored", [observer, daemon, sensor])
        resume_s = resumed[0]["t"] - t_up
        if arm_wired:
            back = wait_until(lambda: [j for j in observer.events("joints")[n_joints:] if j["state"] == "tracking"],
                              60, "JointCommand state tracking after restore", [observer, daemon])
            resume_s = back[0]["t"] - t_up
        print(f"\nmulti-host: cut->hold at the dashboard host {hold_after_cut_s if hold_after_cut_s is None else f'{hold_after_cut_s:.3f} s'}"
              f" (hold_after_ms={HOLD_AFTER_MS:g}); restore->resume {resume_s:.3f} s; "
              f"arm stage {'wired: asserted on JointCommand.state' if arm_wired else 'NOT wired yet: WAITING, asserted on Status only'}")
        assert not observer.events("invalid")
        t0 = time.monotonic()
        daemon.proc.send_signal(signal.SIGTERM)
        daemon.proc.wait(timeout=10)
        print(f"multi-host: daemon SIGTERM exit {time.monotonic() - t0:.3f} s")
        assert daemon.proc.returncode == 0, daemon.log.read_text()[-3000:]
    finally:
        for p in reversed(procs):
            if isinstance(p, ConfiguredDaemon):
                p.kill()
            else:
                p.stop()
        cell.close()

"""Sensor host, daemon host and dashboard host in separate network namespaces, joined only through a router.

    [sensor ns: kinect0] --veth--+                        +--veth-- [daemon ns: teleopd run,
    [sensor2 ns: kinect1] --veth--+- [router ns: teleopd  -+            kinect0->arm0, kinect1->arm1]
                                          router]        +--veth-- [dash ns: observer]

No IP routing between the hosts: everything passes through the Zenoh router, as on a cell network where the
router is the only meeting point. Commands flow end to end; cutting the sensor's link (ip link set down)
puts its arm in `hold` while the other binding of the same daemon keeps tracking (bindings do not stall
each other); restoring it resumes tracking.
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

from .conftest import ROOT, stop_process
from .deploy_helpers import ConfiguredDaemon, RouterProcess, local_config

HOLD_AFTER_MS = 200.0  # the daemon's safety.hold_after_ms in this test (the shipped default)
HOSTS = ("sensor", "sensor2", "daemon", "dash")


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
pytestmark = [pytest.mark.slow, pytest.mark.skipif(_REASON is not None, reason=f"multi-host test skipped: {_REASON}")]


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
    """A test node (`python -m tests.netns_nodes ROLE ENDPOINT [ID]`) inside a namespace, stdout as JSON lines."""

    def __init__(self, ns: str, role: str, endpoint: str, log: Path, *extra: str):
        self.log = log
        self._file = open(log, "w")
        self.proc = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "tests.netns_nodes", role,
                                      endpoint, *extra], stdout=self._file, stderr=subprocess.STDOUT, cwd=ROOT,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def events(self, kind: str | None = None, robot_id: str | None = None) -> list[dict]:
        out = []
        for line in self.log.read_text().splitlines():
            if line.startswith("{") and line.endswith("}"):
                event = json.loads(line)
                if (kind is None or event["kind"] == kind) and (robot_id is None or event.get("robot_id") == robot_id):
                    out.append(event)
        return out

    def stop(self) -> None:
        stop_process(self.proc)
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

{bindings}"""

BINDING_TOML = """
[[bindings]]
sensor_id = "{sensor}"
robot_id = "{robot}"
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
        bindings = "".join(BINDING_TOML.format(sensor=s, robot=r, hold=HOLD_AFTER_MS)
                           for s, r in (("kinect0", "arm0"), ("kinect1", "arm1")))
        daemon = ConfiguredDaemon(tmp_path, DAEMON_TOML.format(endpoint=cell.endpoint("daemon"), bindings=bindings),
                                  netns=cell.ns["daemon"])
        procs.append(daemon)
        observer = NsProcess(cell.ns["dash"], "observe", cell.endpoint("dash"), tmp_path / "observer.log")
        procs.append(observer)
        wait_until(lambda: observer.events("ready"), 30, "the dashboard host's observer", [observer])
        wait_until(lambda: observer.events("status"), 90, "Status from the daemon host at the dashboard host",
                   [observer, daemon])
        sensors = [
            NsProcess(cell.ns["sensor"], "sensor", cell.endpoint("sensor"), tmp_path / "sensor.log", "kinect0"),
            NsProcess(cell.ns["sensor2"], "sensor", cell.endpoint("sensor2"), tmp_path / "sensor2.log", "kinect1"),
        ]
        procs += sensors
        alive = [observer, daemon, *sensors]

        def status(robot: str, since: int = 0) -> list[dict]:
            return observer.events("status", robot)[since:]

        def joints(robot: str, since: int = 0) -> list[dict]:
            return observer.events("joints", robot)[since:]

        # 1. End to end, both bindings: sensor hosts -> router -> daemon host -> router -> dashboard host.
        for robot in ("arm0", "arm1"):
            flowing = wait_until(lambda robot=robot: [s for s in status(robot) if s["processed"] >= 30], 60,
                                 f"frames processed for {robot}", alive)
        arm_wired = flowing[-1]["state"] is not None  # Status carries the arm state once the arm stage runs
        if arm_wired:
            for robot in ("arm0", "arm1"):
                wait_until(lambda robot=robot: any(j["state"] == "tracking" for j in joints(robot)), 60,
                           f"JointCommands of {robot} in state tracking at the dashboard host", alive)

        # 2. Cut the first sensor's link: its input goes stale and arm0 holds; arm1 keeps tracking.
        n0, n1 = len(status("arm0")), len(status("arm1"))
        j0, j1 = len(joints("arm0")), len(joints("arm1"))
        t_cut = time.monotonic()
        cell.set_link("sensor", up=False)
        stale = wait_until(lambda: [s for s in status("arm0", n0)
                                    if s["input_age_ms"] is not None and s["input_age_ms"] > HOLD_AFTER_MS], 30,
                           "Status reporting stale input for arm0 after the cut", [observer, daemon])
        frozen_in = stale[0]["skeletons_in"]
        hold_after_cut_s = None
        if arm_wired:
            holds = wait_until(lambda: [j for j in joints("arm0", j0) if j["state"] == "hold"], 30,
                               "JointCommand state hold for arm0 after the cut", [observer, daemon])
            hold_after_cut_s = holds[0]["t"] - t_cut
        time.sleep(1.0)  # stay cut a moment: no frame may arrive while the link is down
        assert status("arm0")[-1]["skeletons_in"] == frozen_in
        # The other binding never noticed: its frames kept flowing and its arm kept tracking.
        during = status("arm1", n1)
        assert during and all(s["input_age_ms"] is not None and s["input_age_ms"] < HOLD_AFTER_MS for s in during), (
            during
        )
        assert during[-1]["skeletons_in"] > during[0]["skeletons_in"]
        if arm_wired:
            assert {j["state"] for j in joints("arm1", j1)} == {"tracking"}

        # 3. Restore: frames flow again and arm0 resumes.
        n0, j0 = len(status("arm0")), len(joints("arm0"))
        t_up = time.monotonic()
        cell.set_link("sensor", up=True)
        resumed = wait_until(lambda: [s for s in status("arm0", n0)
                                      if s["skeletons_in"] > frozen_in and s["input_age_ms"] is not None
                                      and s["input_age_ms"] < HOLD_AFTER_MS], 60,
                             "frames flowing again after the link is restored", alive)
        resume_s = resumed[0]["t"] - t_up
        if arm_wired:
            back = wait_until(lambda: [j for j in joints("arm0", j0) if j["state"] == "tracking"], 60,
                              "JointCommand state tracking for arm0 after restore", [observer, daemon])
            resume_s = back[0]["t"] - t_up
        hold_text = "n/a" if hold_after_cut_s is None else f"{hold_after_cut_s:.3f} s"
        asserted_on = "wired: asserted on JointCommand.state" if arm_wired else "not wired: asserted on Status only"
        print(
            f"\nmulti-host: cut->hold at the dashboard host {hold_text} (hold_after_ms={HOLD_AFTER_MS:g}); "
            f"restore->resume {resume_s:.3f} s; other binding kept tracking; arm stage {asserted_on}"
        )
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

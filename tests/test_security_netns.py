"""Each role's limits across network namespaces: hosts joined only through a real router with the generated ACL.

    [sensor ns]  --veth--+                               +--veth-- [daemon ns]
    [robot ns]   --veth--+-- [router ns: teleopd router, -+--veth-- [dash ns]
                               mTLS + make_cell.py ACL]

Every identity is the one tools/make_cell.py writes for the shipped cell description; each test runs real
nodes (tests/netns_nodes.py) with those identities and asserts on what the receiving node actually got:
the forbidden messages never arrive, the allowed ones (positive controls) do.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from .conftest import ROOT, stop_process
from .deploy_helpers import RouterProcess, make_cell
from .test_multihost import _REASON, Cell, NsProcess, wait_until

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(_REASON is not None, reason=f"network-namespace test skipped: {_REASON}")]

# Cell's namespaces (from test_multihost) and the role each plays here.
SENSOR, ROBOT, DAEMON, DASH = "sensor", "sensor2", "daemon", "dash"
ROS_COMMANDS = "0/teleop/arm0/joint_commands/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9"
TOKEN = "netns-dashboard-token-0123456789"


class Net:
    """The namespaces, the generated cell and its router."""

    def __init__(self, tmp):
        self.tmp = tmp
        self.ns = Cell()
        try:
            names = tuple(f"IP:{ip}" for ip in self.ns.router_ip.values())
            self.cell = make_cell(tmp / "cell", "tls/0.0.0.0:7447", listen="tls/0.0.0.0:7447", names=names)
            self.other = make_cell(tmp / "other", "tls/0.0.0.0:7447", names=names)  # another CA: strangers
            self.router = RouterProcess(tmp, self.cell / "router" / "router-mtls-acl.json5", netns=self.ns.ns["router"])
            self.router.wait_ready()
        except BaseException:
            self.ns.close()
            raise
        self.procs: list[NsProcess] = []
        self.n = 0

    def endpoint(self, host: str) -> str:
        return self.ns.endpoint(host).replace("tcp/", "tls/")

    def node(self, host: str, role: str, identity: str, *args: str, cell=None) -> NsProcess:
        self.n += 1
        config = str((cell or self.cell) / identity / "client-mtls.json5")
        p = NsProcess(self.ns.ns[host], role, self.endpoint(host), self.tmp / f"{self.n}-{role}-{identity}.log",
                      config, *args)
        self.procs.append(p)
        return p

    def listen(self, host: str, identity: str, *keyexprs: str) -> NsProcess:
        p = self.node(host, "listen", identity, *keyexprs)
        wait_until(lambda: p.events("ready"), 30, f"{identity} listening", [p])
        time.sleep(0.5)  # its subscriptions reach the router and the publishers
        return p

    def publish(self, host: str, identity: str, tag: int, *keys: str, cell=None) -> NsProcess:
        return self.node(host, "publish", identity, str(tag), *keys, cell=cell)

    def close(self) -> None:
        for p in self.procs:
            p.stop()
        self.router.stop()
        self.ns.close()


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    n = Net(tmp_path_factory.mktemp("netns-security"))
    yield n
    n.close()


def finished(*publishers: NsProcess, timeout: float = 40) -> None:
    """Until every publisher has sent everything (or was refused) and exited."""
    wait_until(lambda: all(p.proc.poll() is not None for p in publishers), timeout, "the publishers to finish")
    for p in publishers:
        assert p.events("sent") or p.events("refused"), p.log.read_text()[-2000:]


def tags(listener: NsProcess, key_part: str = "") -> set[int]:
    return {e["tag"] for e in listener.events("sample") if key_part in e["key"]}


def test_sensor_cannot_inject_another_sensors_frames(net):
    """kinect0's identity publishing kinect1's skeleton: the daemon host receives kinect0's frames, not those."""
    # A daemon may subscribe to its bindings' keys only (a wildcard subscription would be refused).
    daemon = net.listen(DAEMON, "daemon-teleopd0", "teleop/sensor/kinect0/skeleton", "teleop/sensor/kinect1/skeleton")
    forged = net.publish(SENSOR, "sensor-kinect0", 1, "teleop/sensor/kinect1/skeleton")
    own = net.publish(SENSOR, "sensor-kinect0", 2, "teleop/sensor/kinect0/skeleton")
    real = net.publish(ROBOT, "sensor-kinect1", 3, "teleop/sensor/kinect1/skeleton")  # kinect1's own identity
    finished(forged, own, real)
    wait_until(lambda: {2, 3} <= tags(daemon), 10, "the sensors' own frames at the daemon host", [daemon])
    time.sleep(0.5)
    assert tags(daemon, "kinect0") == {2} and tags(daemon, "kinect1") == {3}, daemon.events("sample")[-5:]
    assert len(daemon.events("sample")) == 40  # 20 + 20: every allowed frame, and not one forged


def test_dashboard_cannot_command_an_arm(net):
    """An observer's JointCommand or ROS 2 joint command never reaches the robot host; the daemon's do."""
    robot = net.listen(ROBOT, "robot-arm0", "teleop/robot/arm0/joints", "teleop/robot/arm0/gripper",
                       "0/teleop/arm0/joint_commands/**")
    observer = net.listen(DASH, "observer-recorder0", "teleop/**", "0/teleop/**")  # sees whatever gets through
    forged = net.publish(DASH, "observer-dashboard0", 4, "teleop/robot/arm0/joints", "teleop/robot/arm0/gripper",
                         ROS_COMMANDS)
    real = net.publish(DAEMON, "daemon-teleopd0", 5, "teleop/robot/arm0/joints", ROS_COMMANDS)
    finished(forged, real)
    wait_until(lambda: tags(robot, "teleop/robot/arm0/joints") == {5} and tags(robot, "joint_commands") == {5}, 10,
               "the daemon's commands at the robot host", [robot])
    time.sleep(0.5)
    assert tags(robot) == {5}, robot.events("sample")[-5:]
    assert tags(observer) == {5}, observer.events("sample")[-5:]


def test_robot_host_cannot_publish_sensor_frames(net):
    """arm0's host publishing kinect0 frames or arm1's state: the daemon host gets only arm0's own state."""
    daemon = net.listen(DAEMON, "daemon-teleopd0", "teleop/sensor/kinect0/skeleton", "teleop/sensor/kinect0/depth",
                        "teleop/robot/arm0/state", "teleop/robot/arm1/state")
    observer = net.listen(DASH, "observer-recorder0", "teleop/**")
    forged = net.publish(ROBOT, "robot-arm0", 6, "teleop/sensor/kinect0/skeleton", "teleop/sensor/kinect0/depth",
                         "teleop/robot/arm1/state")
    own = net.publish(ROBOT, "robot-arm0", 7, "teleop/robot/arm0/state")
    finished(forged, own)
    wait_until(lambda: 7 in tags(daemon), 10, "arm0's state at the daemon host", [daemon])
    time.sleep(0.5)
    for receiver in (daemon, observer):
        assert tags(receiver) == {7}, receiver.events("sample")[-5:]
        assert {e["key"] for e in receiver.events("sample")} == {"teleop/robot/arm0/state"}


def test_stranger_without_credentials_cannot_connect(net):
    """No certificate, another CA's certificate, or plain TCP: the session is refused and nothing arrives."""
    daemon = net.listen(DAEMON, "daemon-teleopd0", "teleop/sensor/kinect0/skeleton")
    observer = net.listen(ROBOT, "observer-recorder0", "teleop/**")
    no_cert = net.tmp / "no-cert.json5"
    text = (net.cell / "observer-dashboard0" / "client-mtls.json5").read_text()
    no_cert.write_text("\n".join(line for line in text.splitlines()
                                 if "enable_mtls" not in line and "connect_certificate" not in line
                                 and "connect_private_key" not in line))
    forged_ca = net.other / "sensor-kinect0" / "client-mtls.json5"  # the right name, signed by another CA
    forged_ca.write_text(forged_ca.read_text().replace(str(net.other / "sensor-kinect0" / "certs" / "ca.pem"),
                                                       str(net.cell / "sensor-kinect0" / "certs" / "ca.pem")))
    plain = net.tmp / "plain.json5"
    plain.write_text('{ mode: "client", scouting: { multicast: { enabled: false } } }')
    strangers = [net.node(DASH, "publish", "observer-dashboard0", "8", "teleop/sensor/kinect0/skeleton")]
    for config in (no_cert, forged_ca):
        strangers.append(NsProcess(net.ns.ns[DASH], "publish", net.endpoint(DASH), net.tmp / f"{config.stem}.log",
                                   str(config), "9", "teleop/sensor/kinect0/skeleton"))
    strangers.append(NsProcess(net.ns.ns[DASH], "publish", net.ns.endpoint(DASH), net.tmp / "plain-tcp.log",
                               str(plain), "9", "teleop/sensor/kinect0/skeleton"))
    net.procs += strangers[1:]
    finished(*strangers)
    assert all(s.events("refused") for s in strangers[1:]), [s.log.read_text()[-500:] for s in strangers[1:]]
    assert strangers[0].events("sent")  # positive control: the cell's own identity connects from the same host
    time.sleep(0.5)
    assert tags(daemon) == tags(observer) == set()  # nothing arrived (the observer identity may not publish either)


def test_dashboard_page_refuses_requests_without_token(net):
    """The dashboard host's page on its LAN address: no start without a token; 401 without it; live data with it."""
    dash_ip = "10.231.4.1"  # the dash host's end of its link (test_multihost.Cell numbering)
    config = str(net.cell / "observer-dashboard0" / "client-mtls.json5")
    base = ["ip", "netns", "exec", net.ns.ns[DASH], sys.executable, "-m", "teleopd", "dashboard", "-m", "client",
            "-e", net.endpoint(DASH), "--zenoh-config", config, "--http", f"{dash_ip}:8080"]
    refused = subprocess.run(base, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "without a token" in refused.stderr, refused.stderr
    token_file = net.tmp / "dashboard.token"
    token_file.write_text(TOKEN)
    token_file.chmod(0o600)
    log = net.tmp / "dashboard.log"
    with open(log, "w") as out:
        dash = subprocess.Popen([*base, "--token-file", str(token_file)], cwd=ROOT, stdout=out,
                                stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        wait_until(lambda: "dashboard on http://" in log.read_text() or dash.poll() is not None, 60, "the dashboard")
        assert dash.poll() is None, log.read_text()
        time.sleep(1.0)  # the dashboard's subscriptions reach the router
        finished(net.publish(SENSOR, "sensor-kinect0", 10, "teleop/sensor/kinect0/skeleton"))  # what the page shows
        browser = NsProcess(net.ns.ns["router"], "web", f"http://{dash_ip}:8080/", net.tmp / "web.log", TOKEN)
        net.procs.append(browser)
        wait_until(lambda: browser.proc.poll() is not None, 60, "the browser's requests")
        results = {e["probe"]: e for e in browser.events("web")}
        assert {p: r["status"] for p, r in results.items()} == {
            "no token": 401, "wrong token": 401, "bearer": 200, "query": 200, "ws no token": 401, "ws token": 101,
        }, results
        assert "skeleton" in results["ws token"]["views"], results  # live data through the ACL, to the token holder
    finally:
        stop_process(dash)
    print("\nnetns dashboard: " + json.dumps({p: r["status"] for p, r in results.items()}))

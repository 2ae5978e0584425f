"""The generated cell security (tools/make_cell.py for deploy/zenoh/cell.toml) on loopback, with a real router.

An unauthenticated node cannot connect; each identity may publish only its own keys (kinect1 cannot speak for
kinect0, a dashboard cannot command an arm, a robot host cannot publish frames); the roles that may do
something really can (every negative has its positive control), the real daemon included.
"""

from __future__ import annotations

import time

import pytest

from teleopd import messages

from .conftest import query_one
from .deploy_helpers import ConfiguredDaemon, RouterProcess, cannot_connect, local_config, make_cell, open_node, tls_endpoint, wait_for
from .frames import skeleton

JOINTS = "teleop/robot/arm0/joints"
SKELETON = "teleop/sensor/kinect0/skeleton"


def joint_command(seq: int, source: str) -> dict:
    """A well-formed JointCommand; `source.sensor_id` tells the test who sent it."""
    return messages.make(
        "teleop.JointCommand", robot_id="arm0", seq=seq, stamp_ns=time.time_ns(),
        source={"sensor_id": source, "seq": seq, "stamp_ns": time.time_ns()},
        names=["joint1"], positions=[0.1], velocities=[0.0], target=[0.3, 0.0, 0.3], reachable=True,
        ik_error_m=0.0, mode="direct", state="tracking")


@pytest.fixture(scope="module")
def endpoint():
    return tls_endpoint()


@pytest.fixture(scope="module")
def cell(tmp_path_factory, endpoint):
    return make_cell(tmp_path_factory.mktemp("cell"), endpoint)


@pytest.fixture
def mtls_router(tmp_path, cell, endpoint):
    router = RouterProcess(tmp_path, cell / "router" / "router-mtls-acl.json5")
    router.wait_ready()
    yield endpoint
    router.stop()


def node(cell, identity: str, auth: str = "mtls"):
    return open_node(cell / identity / f"client-{auth}.json5")


def test_unauthenticated_nodes_cannot_connect(tmp_path, cell, mtls_router, tmp_path_factory):
    endpoint = mtls_router
    # No client certificate (TLS only): refused by mutual TLS.
    assert cannot_connect(local_config("client-tls.json5", tmp_path, endpoint=endpoint, certs=cell / "router" / "certs"))
    # A certificate of another CA, even with an identity of this cell: refused.
    other = make_cell(tmp_path_factory.mktemp("other-cell"), endpoint)
    forged = other / "daemon-teleopd0" / "client-mtls.json5"
    forged.write_text(forged.read_text().replace(f"{other}/daemon-teleopd0/certs/ca.pem", f"{cell}/router/certs/ca.pem"))
    assert cannot_connect(forged)
    # Plain TCP, or any peer at all, on the TLS port: refused.
    assert cannot_connect(connect=endpoint.replace("tls/", "tcp/"))
    assert cannot_connect(connect=endpoint, mode="peer")
    # Positive control: the cell's own certificate connects.
    assert not cannot_connect(cell / "sensor-kinect0" / "client-mtls.json5")


def test_identities_with_the_real_daemon(tmp_path, cell, mtls_router):
    """The real daemon (identity daemon-teleopd0) counts exactly kinect0's own frames; only it commands arm0."""
    daemon_zenoh = cell / "daemon-teleopd0" / "client-mtls.json5"
    d = ConfiguredDaemon(tmp_path, f'[zenoh]\nmode = "client"\nconnect = ["{mtls_router}"]\nconfig_file = "{daemon_zenoh}"\n'
                         "[[bindings]]\n[bindings.hand]\nenabled = false\n[bindings.gesture]\nenabled = false\n")
    names = ("sensor-kinect0", "sensor-kinect1", "observer-dashboard0", "robot-arm0")
    sessions = {i: node(cell, i) for i in names}
    sensor, kinect1, dashboard, robot = (sessions[i] for i in names)
    # The robot host's attempts come from a second session (a session delivers its own puts to itself locally).
    robot_host = sessions["robot-arm0 (2)"] = node(cell, "robot-arm0")
    try:
        d.wait_ready(dashboard)  # observers may query liveliness
        commands: list[dict] = []
        robot_sub = robot.declare_subscriber(JOINTS, lambda s: commands.append(messages.decode(s.payload.to_bytes())))
        seen_by_dashboard: list[str] = []
        dash_sub = dashboard.declare_subscriber("teleop/daemon/**", lambda s: seen_by_dashboard.append(str(s.key_expr)))
        time.sleep(0.5)  # subscriptions propagate through the router

        # Others try to inject kinect0's frames: a dashboard, the robot host, and the other sensor.
        for seq in range(1000, 1010):
            dashboard.put(SKELETON, messages.encode(skeleton(seq)))
            robot_host.put(SKELETON, messages.encode(skeleton(seq + 100)))
            kinect1.put(SKELETON, messages.encode(skeleton(seq + 200)))
        # A dashboard, the sensor and the robot host try to publish a JointCommand.
        dashboard.put(JOINTS, messages.encode(joint_command(1, "dashboard")))
        sensor.put(JOINTS, messages.encode(joint_command(2, "sensor")))
        robot_host.put(JOINTS, messages.encode(joint_command(3, "robot")))
        # kinect0's own frames.
        for seq in range(1, 11):
            sensor.put(SKELETON, messages.encode(skeleton(seq)))
            time.sleep(0.02)

        # The daemon got exactly the sensor's 10 frames and nothing of the others'.
        wait_for(lambda: (st := query_one(dashboard, "teleop/daemon/teleopd0/status"))
                 and st["bindings"][0]["skeletons_in"] >= 10, what="the sensor's frames in Status")
        time.sleep(0.5)
        status = query_one(dashboard, "teleop/daemon/teleopd0/status")
        b = status["bindings"][0]
        assert b["skeletons_in"] == 10, b
        assert b["last_seq"] == 10 and status["counters"]["decode_errors_total"] == 0

        # Positive control for commands: the daemon's identity may publish them and the robot host receives them.
        daemon_id = node(cell, "daemon-teleopd0")
        try:
            daemon_id.put(JOINTS, messages.encode(joint_command(4, "daemon")))
            wait_for(lambda: any(c["source"]["sensor_id"] == "daemon" for c in commands), what="the daemon's command")
            time.sleep(0.3)
        finally:
            daemon_id.close()
        sources = {c["source"]["sensor_id"] for c in commands}
        assert not sources & {"dashboard", "sensor", "robot"}, sources
        # Dashboards do receive the daemon's Status stream (they may subscribe).
        assert "teleop/daemon/teleopd0/status" in seen_by_dashboard
        robot_sub.undeclare()
        dash_sub.undeclare()
        elapsed = d.stop()
        assert d.proc.returncode == 0, d.log.read_text()
        print(f"daemon behind mTLS+ACL router: SIGTERM exit in {elapsed:.3f} s")
    finally:
        for s in sessions.values():
            s.close()
        d.kill()


def test_user_password_auth_and_acl(tmp_path, cell, endpoint):
    router = RouterProcess(tmp_path, cell / "router" / "router-usrpwd-acl.json5")
    router.wait_ready()

    def with_password(identity: str, user: str, password: str):
        f = tmp_path / f"{identity}-{user}.json5"
        text = (cell / identity / "client-usrpwd.json5").read_text()
        real = text.split('password: "', 1)[1].split('"', 1)[0]
        f.write_text(text.replace(f'user: "{identity}"', f'user: "{user}"').replace(real, password))
        return f

    opened = []
    try:
        real_password = (cell / "router" / "credentials.txt").read_text().splitlines()[0].split(":", 1)[1]
        assert cannot_connect(with_password("sensor-kinect0", "sensor-kinect0", "wrong"))
        assert cannot_connect(with_password("sensor-kinect0", "nobody", real_password))
        assert cannot_connect(local_config("client-tls.json5", tmp_path, endpoint=endpoint,
                                           certs=cell / "router" / "certs"))  # no credentials
        sensor, kinect1, daemon_, dashboard, robot = (node(cell, i, "usrpwd") for i in (
            "sensor-kinect0", "sensor-kinect1", "daemon-teleopd0", "observer-dashboard0", "robot-arm0"))
        opened += [sensor, kinect1, daemon_, dashboard, robot]
        frames: list[int] = []
        daemon_.declare_subscriber(SKELETON, lambda s: frames.append(messages.decode(s.payload.to_bytes())["seq"]))
        commands: list[str] = []
        robot.declare_subscriber(JOINTS, lambda s: commands.append(
            messages.decode(s.payload.to_bytes())["source"]["sensor_id"]))
        time.sleep(0.5)
        dashboard.put(SKELETON, messages.encode(skeleton(666)))
        kinect1.put(SKELETON, messages.encode(skeleton(667)))
        dashboard.put(JOINTS, messages.encode(joint_command(1, "dashboard")))
        sensor.put(SKELETON, messages.encode(skeleton(1)))
        daemon_.put(JOINTS, messages.encode(joint_command(2, "daemon")))
        wait_for(lambda: 1 in frames and "daemon" in commands, what="allowed messages")
        time.sleep(0.3)
        assert frames == [1]  # neither the dashboard's frame 666 nor kinect1's 667 reached the daemon
        assert commands == ["daemon"]  # nor the dashboard's JointCommand the robot host
    finally:
        for s in opened:
            s.close()
        router.stop()

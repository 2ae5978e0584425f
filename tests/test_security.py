"""The shipped deploy/zenoh security configs, on loopback with certificates made by the shipped script.

An unauthenticated peer cannot connect, a dashboard cannot publish a JointCommand, a stranger cannot inject
sensor frames; the roles that may do something really can (every negative has its positive control).
"""

from __future__ import annotations

import time

import pytest

from teleopd import messages

from .conftest import query_one
from .deploy_helpers import ConfiguredDaemon, RouterProcess, cannot_connect, local_config, make_certs, open_node, tls_endpoint, wait_for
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
def certs(tmp_path_factory):
    return make_certs(tmp_path_factory.mktemp("certs"))


@pytest.fixture
def mtls_router(tmp_path, certs):
    endpoint = tls_endpoint()
    router = RouterProcess(tmp_path, local_config("router-mtls-acl.json5", tmp_path, endpoint=endpoint, certs=certs))
    router.wait_ready()
    yield endpoint
    router.stop()


def node(tmp_path, certs, endpoint: str, role: str):
    return open_node(local_config("client-mtls.json5", tmp_path, endpoint=endpoint, certs=certs, role=role))


def test_unauthenticated_peers_cannot_connect(tmp_path, certs, mtls_router, tmp_path_factory):
    endpoint = mtls_router
    # No client certificate (TLS only): refused by mutual TLS.
    assert cannot_connect(local_config("client-tls.json5", tmp_path, endpoint=endpoint, certs=certs))
    # A certificate from another CA, even with a trusted role name: refused.
    other = make_certs(tmp_path_factory.mktemp("other-ca"))
    forged = local_config("client-mtls.json5", tmp_path, endpoint=endpoint, certs=other, role="daemon")
    forged.write_text(forged.read_text().replace(f"{other}/ca.pem", f"{certs}/ca.pem"))
    assert cannot_connect(forged)
    # Plain TCP, or any peer at all, on the TLS port: refused.
    assert cannot_connect(connect=endpoint.replace("tls/", "tcp/"))
    assert cannot_connect(connect=endpoint, mode="peer")
    # Positive control: the cell's own certificate connects.
    assert not cannot_connect(local_config("client-mtls.json5", tmp_path, endpoint=endpoint, certs=certs, role="sensor"))


def test_roles_with_the_real_daemon(tmp_path, certs, mtls_router):
    endpoint = mtls_router
    daemon_zenoh = local_config("client-mtls.json5", tmp_path, endpoint=endpoint, certs=certs, role="daemon")
    d = ConfiguredDaemon(tmp_path, f'[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\nconfig_file = "{daemon_zenoh}"\n'
                         "[[bindings]]\n[bindings.hand]\nenabled = false\n[bindings.gesture]\nenabled = false\n")
    sessions = {role: node(tmp_path, certs, endpoint, role) for role in ("sensor", "dashboard", "robot")}
    sensor, dashboard, robot = sessions["sensor"], sessions["dashboard"], sessions["robot"]
    stranger = node(tmp_path, certs, endpoint, "robot")  # a valid cert of a role that must not publish frames
    try:
        d.wait_ready(dashboard)  # dashboards may query liveliness
        commands: list[dict] = []
        robot_sub = robot.declare_subscriber(JOINTS, lambda s: commands.append(messages.decode(s.payload.to_bytes())))
        seen_by_dashboard: list[str] = []
        dash_sub = dashboard.declare_subscriber("teleop/daemon/**", lambda s: seen_by_dashboard.append(str(s.key_expr)))
        time.sleep(0.5)  # subscriptions propagate through the router

        # Strangers first: a dashboard and a robot driver try to inject sensor frames.
        for seq in range(1000, 1010):
            dashboard.put(SKELETON, messages.encode(skeleton(seq)))
            stranger.put(SKELETON, messages.encode(skeleton(seq + 100)))
        # A dashboard and the sensor try to publish a JointCommand.
        dashboard.put(JOINTS, messages.encode(joint_command(1, "dashboard")))
        sensor.put(JOINTS, messages.encode(joint_command(2, "sensor")))
        # The sensor's own frames.
        for seq in range(1, 11):
            sensor.put(SKELETON, messages.encode(skeleton(seq)))
            time.sleep(0.02)

        # The daemon got exactly the sensor's 10 frames and nothing of the strangers'.
        status = wait_for(lambda: (st := query_one(dashboard, "teleop/daemon/teleopd0/status"))
                          and st["bindings"][0]["skeletons_in"] >= 10 and st, what="the sensor's frames in Status")
        time.sleep(0.5)
        status = query_one(dashboard, "teleop/daemon/teleopd0/status")
        b = status["bindings"][0]
        assert b["skeletons_in"] == 10, b
        assert b["last_seq"] == 10 and status["counters"]["decode_errors_total"] == 0

        # Positive control for commands: the daemon's identity may publish them and the driver receives them.
        # (A test session with the daemon's certificate: the real daemon publishes JointCommands once the arm
        # stage lands; any that it does publish arrive here too and are checked below.)
        daemon_id = node(tmp_path, certs, endpoint, "daemon")
        try:
            daemon_id.put(JOINTS, messages.encode(joint_command(3, "daemon")))
            wait_for(lambda: any(c["source"]["sensor_id"] == "daemon" for c in commands), what="the daemon's command")
            time.sleep(0.3)
        finally:
            daemon_id.close()
        sources = {c["source"]["sensor_id"] for c in commands}
        assert "dashboard" not in sources and "sensor" not in sources, sources
        # Dashboards do receive the daemon's Status stream (they may subscribe).
        assert "teleop/daemon/teleopd0/status" in seen_by_dashboard
        robot_sub.undeclare()
        dash_sub.undeclare()
        elapsed = d.stop()
        assert d.proc.returncode == 0, d.log.read_text()
        print(f"daemon behind mTLS+ACL router: SIGTERM exit in {elapsed:.3f} s")
    finally:
        for s in (*sessions.values(), stranger):
            s.close()
        d.kill()


def test_user_password_auth_and_acl(tmp_path, certs):
    endpoint = tls_endpoint()
    credentials = tmp_path / "credentials.txt"
    credentials.write_text("sensor:s3nsor\ndaemon:d43mon\ndashboard:d4sh\nrobot:r0bot\n")
    router = RouterProcess(tmp_path, local_config("router-usrpwd-acl.json5", tmp_path, endpoint=endpoint,
                                                  certs=certs, credentials=credentials))
    router.wait_ready()

    def user(name: str, password: str):
        return local_config("client-usrpwd.json5", tmp_path, endpoint=endpoint, certs=certs, user=name,
                            password=password)

    opened = []
    try:
        assert cannot_connect(user("dashboard", "wrong"))
        assert cannot_connect(user("nobody", "d4sh"))
        assert cannot_connect(local_config("client-tls.json5", tmp_path, endpoint=endpoint, certs=certs))  # no credentials
        sensor, daemon_, dashboard, robot = (open_node(user(*c)) for c in (
            ("sensor", "s3nsor"), ("daemon", "d43mon"), ("dashboard", "d4sh"), ("robot", "r0bot")))
        opened += [sensor, daemon_, dashboard, robot]
        frames: list[int] = []
        daemon_.declare_subscriber(SKELETON, lambda s: frames.append(messages.decode(s.payload.to_bytes())["seq"]))
        commands: list[str] = []
        robot.declare_subscriber(JOINTS, lambda s: commands.append(
            messages.decode(s.payload.to_bytes())["source"]["sensor_id"]))
        time.sleep(0.5)
        dashboard.put(SKELETON, messages.encode(skeleton(666)))
        dashboard.put(JOINTS, messages.encode(joint_command(1, "dashboard")))
        sensor.put(SKELETON, messages.encode(skeleton(1)))
        daemon_.put(JOINTS, messages.encode(joint_command(2, "daemon")))
        wait_for(lambda: 1 in frames and "daemon" in commands, what="allowed messages")
        time.sleep(0.3)
        assert frames == [1]  # the dashboard's injected frame 666 never reached the daemon
        assert commands == ["daemon"]  # nor its JointCommand the robot driver
    finally:
        for s in opened:
            s.close()
        router.stop()

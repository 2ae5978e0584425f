"""The generated cell security (tools/make_cell.py for deploy/zenoh/cell.toml) on loopback, with a real router.

An unauthenticated node cannot connect; each identity may publish only its own keys (kinect1 cannot speak for
kinect0, a dashboard cannot command an arm, a robot host cannot publish frames); the roles that may do
something really can (every negative has its positive control), the real daemon included.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest

from teleopd import messages
from teleopd.sim.stick import skeleton

from .conftest import ROOT, query_one, stop_process, wait_for
from .deploy_helpers import (
    ConfiguredDaemon,
    RouterProcess,
    cannot_connect,
    local_config,
    make_cell,
    open_node,
    tls_endpoint,
)

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)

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
    """Without this cell's client certificate (none, another CA's, plain TCP, a peer) nothing connects."""
    endpoint = mtls_router
    # No client certificate (TLS only): refused by mutual TLS.
    no_cert = local_config("client-tls.json5", tmp_path, endpoint=endpoint, certs=cell / "router" / "certs")
    assert cannot_connect(no_cert)
    # A certificate of another CA, even with an identity of this cell: refused.
    other = make_cell(tmp_path_factory.mktemp("other-cell"), endpoint)
    forged = other / "daemon-teleopd0" / "client-mtls.json5"
    forged.write_text(forged.read_text().replace(f"{other}/daemon-teleopd0/certs/ca.pem",
                                                 f"{cell}/router/certs/ca.pem"))
    assert cannot_connect(forged)
    # Plain TCP, or any peer at all, on the TLS port: refused.
    assert cannot_connect(connect=endpoint.replace("tls/", "tcp/"))
    assert cannot_connect(connect=endpoint, mode="peer")
    # Positive control: the cell's own certificate connects.
    assert not cannot_connect(cell / "sensor-kinect0" / "client-mtls.json5")


def test_identities_with_the_real_daemon(tmp_path, cell, mtls_router):
    """The real daemon (daemon-teleopd0, ROS 2 on) counts exactly kinect0's own frames; only it commands arm0."""
    daemon_zenoh = cell / "daemon-teleopd0" / "client-mtls.json5"
    d = ConfiguredDaemon(tmp_path, f'[zenoh]\nmode = "client"\nconnect = ["{mtls_router}"]\n'
                         f'config_file = "{daemon_zenoh}"\n'
                         '[ros2]\nenabled = true\n'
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
        ros_commands: list[str] = []
        ros_sub = robot.declare_subscriber("0/teleop/arm0/joint_commands/**",
                                           lambda s: ros_commands.append(str(s.key_expr)))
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
        # The daemon's real ROS 2 side passes too: its JointState samples and node/publisher tokens reach arm0's host.
        wait_for(lambda: ros_commands, what="the daemon's ROS 2 joint_commands at the robot host")
        assert {k.rsplit("/", 1)[0] for k in ros_commands} == {
            "0/teleop/arm0/joint_commands/sensor_msgs::msg::dds_::JointState_"}
        graph = [str(r.ok.key_expr) for r in robot.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok is not None]
        assert any("/NN/" in k and k.endswith("/%teleop/teleopd") for k in graph), graph
        for leaf in ("joint_commands", "joint_trajectory", "gripper"):
            assert any("/MP/" in k and f"/%teleop%arm0%{leaf}/" in k for k in graph), (leaf, graph)
        ros_sub.undeclare()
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
    """A wrong password, an unknown user or no credentials are refused; the ACL keeps each identity to its own keys."""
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


JOINT_STATE = ("sensor_msgs::msg::dds_::JointState_/"
               "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e")
ROS_COMMANDS = f"0/teleop/arm0/joint_commands/{JOINT_STATE}"


def mp_token(zid: str, node: str) -> str:
    """rmw_zenoh's publisher token for /teleop/arm0/joint_commands of node /teleop/<node>."""
    return f"@ros2_lv/0/{zid}/0/3/MP/%/%teleop/{node}/%teleop%arm0%joint_commands/{JOINT_STATE}/::,1:,:,:,,"


def test_ros2_keys_and_liveliness_tokens_are_pinned(cell, mtls_router):
    """Only the daemon's identity may publish arm0's ROS 2 commands and announce their publisher or its liveness."""
    names = ("daemon-teleopd0", "observer-dashboard0", "robot-arm0", "observer-foxglove0")
    daemon_, dashboard, robot, foxglove = sessions = [node(cell, i) for i in names]
    try:
        got: list[bytes] = []
        robot.declare_subscriber(ROS_COMMANDS, lambda s: got.append(s.payload.to_bytes()))
        tokens = [daemon_.liveliness().declare_token(mp_token(str(daemon_.info.zid()), "teleopd")),
                  dashboard.liveliness().declare_token(mp_token(str(dashboard.info.zid()), "teleopd")),
                  dashboard.liveliness().declare_token(mp_token(str(dashboard.info.zid()), "spoof")),
                  dashboard.liveliness().declare_token("teleop/daemon/teleopd0")]  # "the daemon is alive"
        time.sleep(0.5)
        dashboard.put(ROS_COMMANDS, b"forged")
        daemon_.put(ROS_COMMANDS, b"daemon")
        wait_for(lambda: b"daemon" in got, what="the daemon's ROS 2 command at the robot host")
        time.sleep(0.3)
        assert got == [b"daemon"]
        seen = {str(r.ok.key_expr) for r in robot.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok is not None}
        assert seen == {mp_token(str(daemon_.info.zid()), "teleopd")}, seen
        alive = [r for r in foxglove.liveliness().get("teleop/daemon/*", timeout=2.0) if r.ok is not None]
        assert alive == []  # the dashboard's forged daemon token never reached the router
        tokens.append(daemon_.liveliness().declare_token("teleop/daemon/teleopd0"))  # the daemon's own: seen
        wait_for(lambda: [r for r in foxglove.liveliness().get("teleop/daemon/*", timeout=2.0) if r.ok is not None],
                 what="the daemon identity's liveliness token")
        for t in tokens:
            t.undeclare()
    finally:
        for s in sessions:
            s.close()


def test_new_generation_revokes_the_old_certificate(tmp_path, endpoint):
    """After `generation = 2` for kinect0 and a re-run, its old (leaked) certificate connects but may do nothing."""
    from tools import make_cell as generator

    out = make_cell(tmp_path / "cell", endpoint)
    leaked = tmp_path / "leaked"
    shutil.copytree(out / "sensor-kinect0", leaked)
    config = leaked / "client-mtls.json5"
    config.write_text(config.read_text().replace(str((out / "sensor-kinect0").resolve()), str(leaked)))
    toml = out / "cell.toml"
    toml.write_text(toml.read_text().replace('id = "kinect0"\n', 'id = "kinect0"\ngeneration = 2\n', 1))
    assert "sensor-kinect0" in generator.write_cell(generator.load_cell(toml), out, install_dir=None)
    router = RouterProcess(tmp_path, out / "router" / "router-mtls-acl.json5")
    router.wait_ready()
    sessions = []
    try:
        daemon_, old, new = sessions[:] = [open_node(c) for c in (
            out / "daemon-teleopd0" / "client-mtls.json5", config, out / "sensor-kinect0" / "client-mtls.json5")]
        frames: list[int] = []
        daemon_.declare_subscriber(SKELETON, lambda s: frames.append(messages.decode(s.payload.to_bytes())["seq"]))
        time.sleep(0.5)
        old.put(SKELETON, messages.encode(skeleton(1)))
        new.put(SKELETON, messages.encode(skeleton(2)))
        wait_for(lambda: 2 in frames, what="the new certificate's frame")
        time.sleep(0.3)
        assert frames == [2]
    finally:
        for s in sessions:
            s.close()
        router.stop()


def test_robot_host_behind_the_acl_closes_the_loop_and_nobody_fakes_its_state(tmp_path, cell, mtls_router):
    """`teleopd robot` as robot-arm0 gets the URDF and its commands, feeds the daemon; a forged fault is dropped."""
    daemon_zenoh = cell / "daemon-teleopd0" / "client-mtls.json5"
    d = ConfiguredDaemon(tmp_path, f'[zenoh]\nmode = "client"\nconnect = ["{mtls_router}"]\n'
                         f'config_file = "{daemon_zenoh}"\n'
                         "[[bindings]]\n[bindings.hand]\nenabled = false\n[bindings.gesture]\nenabled = false\n"
                         "[bindings.robot]\nfeedback = true\nfeedback_timeout_ms = 500\n")
    # The readers are another observer's session (a session hears its own puts locally, not through the router).
    identities = ("sensor-kinect0", "observer-dashboard0", "observer-foxglove0")
    sensor, dashboard, reader = (node(cell, i) for i in identities)
    states: list[dict] = []
    commands: list[dict] = []
    subs = [reader.declare_subscriber("teleop/robot/arm0/state",
                                      lambda s: states.append(messages.decode(s.payload.to_bytes()))),
            reader.declare_subscriber(JOINTS, lambda s: commands.append(messages.decode(s.payload.to_bytes())))]
    log = open(tmp_path / "robot.log", "w")
    robot = None
    try:
        d.wait_ready(dashboard)
        robot = subprocess.Popen(
            [sys.executable, "-m", "teleopd", "robot", "--driver", "mujoco", "--robot-id", "arm0", "-m", "client",
             "-e", mtls_router, "--zenoh-config", str(cell / "robot-arm0" / "client-mtls.json5")],
            stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        wait_for(lambda: states, 90, "RobotState from the robot host (it needs the daemon's URDF first)")
        seq = 0
        forged = dict(states[-1], state="fault", message="forged by a dashboard", seq=10**6)
        while not any(c["state"] == "tracking" for c in commands[-10:]) or seq < 60:
            seq += 1
            sensor.put(SKELETON, messages.encode(skeleton(seq)))
            if seq % 5 == 0:  # the dashboard claims the arm faulted
                forged["stamp_ns"], forged["seq"] = time.time_ns(), forged["seq"] + 1
                dashboard.put("teleop/robot/arm0/state", messages.encode(forged))
            time.sleep(1 / 30)
            assert seq < 30 * 60, "the daemon never tracked with the robot host's feedback"
        status = query_one(dashboard, "teleop/daemon/teleopd0/status")["bindings"][0]["feedback"]
        assert status["age_ms"] < 500, status  # the robot host's RobotState reaches the daemon
        assert not [c for c in commands if c.get("reason") == "driver_fault"]  # the forged fault never did
        assert {s["state"] for s in states} == {"ok"}  # nor reached any other reader
        print(f"\nrobot host behind the ACL: {len(states)} RobotState, {len(commands)} JointCommands, "
              f"feedback age {status['age_ms']:.0f} ms")
    finally:
        if robot is not None:
            stop_process(robot)
        log.close()
        for s in subs:
            s.undeclare()
        for s in (sensor, dashboard, reader):
            s.close()
        d.stop()

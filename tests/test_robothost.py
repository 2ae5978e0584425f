"""The robot host: setpoints between commands, which commands it refuses, and its RobotState (real Zenoh, loopback)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from teleopd import keys, messages
from teleopd.bus import open_session
from teleopd.config import ZenohConfig
from teleopd.robothost.host import RobotHost
from teleopd.robothost.setpoint import CommandRejected, JointMap, Setpoints

from .conftest import client_session, free_port, wait_for


def test_setpoint_never_moves_faster_than_the_cap():
    """A command 1 rad away is approached at max_velocity (here 2 rad/s: 0.008 rad per 4 ms cycle), not jumped to."""
    sp = Setpoints(np.full(2, -3.0), np.full(2, 3.0), np.full(2, 2.0))
    sp.start(np.zeros(2))
    sp.command(np.array([1.0, -1.0]), np.zeros(2), 0.0)
    q, qd = sp.next(0.004, 0.004)
    np.testing.assert_allclose(q, [0.008, -0.008])
    np.testing.assert_allclose(qd, [2.0, -2.0])


def test_setpoint_extrapolates_by_the_command_velocity_then_holds_when_stale():
    """Between commands the setpoint moves on with the command's velocity (<= 50 ms); after stale_s it holds still."""
    sp = Setpoints(np.full(1, -3.0), np.full(1, 3.0), np.full(1, 10.0), extrapolate_s=0.05, stale_s=0.5)
    sp.start(np.zeros(1))
    sp.command(np.array([0.0]), np.array([1.0]), 0.0)
    assert sp.next(0.02, 0.02)[0][0] == pytest.approx(0.02)
    assert sp.next(0.2, 0.18)[0][0] == pytest.approx(0.05)  # extrapolation capped at 50 ms
    assert not sp.stale(0.4) and sp.stale(0.6)
    q, qd = sp.next(0.6, 0.4)
    assert q[0] == pytest.approx(0.05) and qd[0] == 0.0


def test_joint_map_needs_every_driver_joint_by_name():
    """Commands are matched by joint name; one lacking a driver joint is refused with the names in the message."""
    jm = JointMap(["a", "b", "c"])
    np.testing.assert_array_equal(jm.order(["c", "a", "b"]), [1, 2, 0])
    with pytest.raises(CommandRejected, match="missing"):
        jm.order(["a", "b"])
    assert list(JointMap(["j1", "j2"], ["shoulder", "elbow"]).order(["elbow", "shoulder"])) == [1, 0]


@pytest.fixture
def sim_host():
    """A mujoco robot host in this process, on a real Zenoh session; and a test session connected to it."""
    pytest.importorskip("mujoco")
    from teleopd.robothost.mujoco_sim import MujocoDriver
    from teleopd.robots import default_urdf_path

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    host_session = open_session(ZenohConfig(listen=[endpoint]))
    driver = MujocoDriver(open(default_urdf_path()).read())
    host = RobotHost(host_session, "teleop", "arm0", driver)
    stop = threading.Event()
    thread = threading.Thread(target=host.run, args=(stop,), daemon=True)
    test_session = client_session(endpoint)
    states: list[tuple[float, dict]] = []
    sub = test_session.declare_subscriber(
        keys.robot_state("teleop", "arm0"),
        lambda s: states.append((time.monotonic(), messages.decode(s.payload.to_bytes(), "teleop.RobotState"))))
    thread.start()
    try:
        wait_for(lambda: len(states) > 5, 20, "RobotState")
        yield host, driver, test_session, states
    finally:
        stop.set()
        thread.join(timeout=5)
        sub.undeclare()
        host.close()
        test_session.close()
        host_session.close()


def command(names, q, seq, state="tracking", reason=None) -> bytes:
    msg = messages.make("teleop.JointCommand", robot_id="arm0", seq=seq, stamp_ns=time.time_ns(),
                        source={"sensor_id": "kinect0", "seq": seq, "stamp_ns": 1}, names=list(names),
                        positions=[float(x) for x in q], velocities=[0.0] * len(q), target=[0.3, 0.0, 0.3],
                        reachable=True, ik_error_m=0.0, mode="mirror", state=state)
    if reason:
        msg["reason"] = reason
    return messages.encode(msg)


def test_robot_state_comes_at_the_rate_with_the_executed_command(sim_host):
    """RobotState (50 Hz) at least as often as the 30 Hz commands, valid, with `source` the last command executed."""
    host, driver, s, states = sim_host
    q = driver.neutral + 0.1
    t0 = time.monotonic()
    for seq in range(1, 31):
        s.put(keys.joints("teleop", "arm0"), command(driver.joint_names, q, seq))
        time.sleep(1 / 30)
    t1 = time.monotonic()
    time.sleep(0.3)
    assert sum(t0 <= t <= t1 for t, _ in states) >= 30, "as many states as the commands sent meanwhile"
    recent = [m for _, m in states]
    assert recent[-1]["source"]["seq"] == 30 and recent[-1]["source"]["state"] == "tracking"
    np.testing.assert_allclose(recent[-1]["positions"], q, atol=2e-3)
    assert recent[-1]["state"] == "ok" and "gripper" in recent[-1] and len(recent[-1]["efforts"]) == 6


def test_commands_for_other_joints_are_refused_and_counted(sim_host):
    """A JointCommand naming joints this arm lacks is refused (counted by reason) and the arm stays put."""
    host, driver, s, states = sim_host
    for seq in range(1, 6):
        s.put(keys.joints("teleop", "arm0"), command([f"other_{i}" for i in range(6)], driver.neutral + 0.5, seq))
        time.sleep(0.02)
    wait_for(lambda: host.rejected["names"] == 5, 5, "rejections")
    np.testing.assert_allclose(states[-1][1]["positions"], driver.neutral, atol=1e-3)
    assert "source" not in states[-1][1]


def test_a_hold_for_lack_of_feedback_is_not_a_target(sim_host):
    """A daemon holding with reason feedback_timeout does not know where the arm is: the host keeps it still."""
    host, driver, s, states = sim_host
    for seq in range(1, 16):
        s.put(keys.joints("teleop", "arm0"),
              command(driver.joint_names, driver.neutral + 0.4, seq, state="hold", reason="feedback_timeout"))
        time.sleep(1 / 30)
    time.sleep(0.2)
    assert states[-1][1]["source"]["state"] == "hold"
    np.testing.assert_allclose(states[-1][1]["positions"], driver.neutral, atol=1e-3)

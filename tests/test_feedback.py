"""The arm stage with robot feedback: when it holds, why, and where it resumes (real Pinocchio model, no bus)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from teleopd import messages
from teleopd.config import BindingConfig, RobotConfig
from teleopd.pipeline import Frame
from teleopd.sim.stick import STANDING
from teleopd.stages.arm import ArmStage

TIMEOUT_S = 0.25
LIMIT = 0.35


def stage(feedback: bool = True) -> ArmStage:
    robot = RobotConfig(feedback=feedback, feedback_timeout_ms=TIMEOUT_S * 1e3, tracking_error_limit=LIMIT)
    return ArmStage(dataclasses.replace(BindingConfig(), robot=robot))


def frame(seq: int, now_s: float) -> Frame:
    joints = {k: np.asarray(v, dtype=float) for k, v in STANDING.items()}
    f = Frame("kinect0", seq, int(now_s * 1e9), 0, now_s, {1: joints})
    f.body_id = 1
    return f


def state(arm: ArmStage, q, driver_state: str = "ok", source: dict | None = None) -> dict:
    msg = messages.make("teleop.RobotState", robot_id="arm0", seq=1, stamp_ns=1, driver="mujoco",
                        names=list(arm.robot.joint_names), positions=[float(x) for x in q],
                        velocities=[0.0] * arm.robot.nq, state=driver_state, message="")
    if source:
        msg["source"] = source
    return messages.decode(messages.encode(msg))  # exactly what a subscriber delivers


def run(arm: ArmStage, seq: int, now_s: float) -> dict:
    f = frame(seq, now_s)
    arm.run(f)
    return f.outputs[-1][1]


def follow(arm: ArmStage, t0: float, frames: int) -> tuple[dict, float]:
    """Frames at 30 Hz with the robot measuring exactly what it was sent."""
    cmd, t = None, t0
    for i in range(frames):
        t = t0 + i / 30
        if cmd is not None:
            arm.feedback.offer(state(arm, cmd["positions"], source={"seq": cmd["seq"], "stamp_ns": cmd["stamp_ns"]}),
                               int(t * 1e9))
        cmd = run(arm, i + 1, t)
    return cmd, t


def test_without_feedback_nothing_holds():
    """feedback = false: no RobotState at all, and the arm tracks (Status still reports feedback)."""
    arm = stage(feedback=False)
    cmd = run(arm, 1, 100.0)
    assert cmd["state"] == "tracking"
    assert arm.status()["feedback"]["age_ms"] is None


def test_holds_until_the_first_feedback_then_starts_from_the_measured_joints():
    """feedback = true: hold (no_feedback) until a RobotState arrives; then the commands start where the arm is."""
    arm = stage()
    cmd = run(arm, 1, 100.0)
    assert (cmd["state"], cmd["reason"]) == ("hold", "no_feedback")
    measured = arm.robot.neutral + 0.2
    arm.feedback.offer(state(arm, measured), int(100.02 * 1e9))
    cmd = run(arm, 2, 100.033)
    assert cmd["state"] == "tracking"
    # From rest, one 33 ms step moves at most a dt^2 = 10 * 0.033^2 rad.
    assert np.abs(np.array(cmd["positions"]) - measured).max() <= 10 * 0.034**2


def test_feedback_older_than_the_timeout_holds():
    """No RobotState for longer than feedback_timeout_ms: hold (feedback_timeout) with zero velocity at the end."""
    arm = stage()
    _, t = follow(arm, 100.0, 30)
    cmds = [run(arm, 100 + i, t + (i + 1) / 30) for i in range(20)]
    holds = [c for c in cmds if c["state"] == "hold"]
    assert holds and all(c["reason"] == "feedback_timeout" for c in holds)
    first = next(i for i, c in enumerate(cmds) if c["state"] == "hold")
    assert (first + 1) / 30 <= TIMEOUT_S + 1 / 30 + 1e-9, "within the timeout, to the frame"
    assert not any(cmds[-1]["velocities"])


def test_a_driver_fault_holds_at_once_and_recovers_from_measured():
    """RobotState `fault`: the next command holds (driver_fault); `ok` again: tracking resumes from the measurement."""
    arm = stage()
    cmd, t = follow(arm, 100.0, 30)
    arm.feedback.offer(state(arm, cmd["positions"], "fault"), int((t + 0.01) * 1e9))
    held = run(arm, 31, t + 1 / 30)
    assert (held["state"], held["reason"]) == ("hold", "driver_fault")
    arm.feedback.offer(state(arm, cmd["positions"], "estop"), int((t + 0.05) * 1e9))
    assert run(arm, 32, t + 2 / 30)["reason"] == "driver_estop"
    moved = np.array(cmd["positions"]) + 0.3  # the operator moved the arm while it was stopped
    arm.feedback.offer(state(arm, moved), int((t + 0.08) * 1e9))
    back = run(arm, 33, t + 3 / 30)
    assert back["state"] == "tracking"
    assert np.abs(np.array(back["positions"]) - moved).max() <= 10 * 0.034**2
    assert arm.status()["feedback"]["holds"] == 2  # the first frame (no feedback yet), then fault..estop as one


def test_tracking_error_above_the_limit_holds_and_shows_per_joint_in_status():
    """Measured further than tracking_error_limit from the executed command: hold (tracking_error); Status shows it."""
    arm = stage()
    cmd, t = follow(arm, 100.0, 30)
    lagging = np.array(cmd["positions"])
    lagging[1] -= LIMIT + 0.05
    arm.feedback.offer(state(arm, lagging, source={"seq": cmd["seq"], "stamp_ns": cmd["stamp_ns"]}),
                       int((t + 0.01) * 1e9))
    held = run(arm, 31, t + 1 / 30)
    assert (held["state"], held["reason"]) == ("hold", "tracking_error")
    fb = arm.status()["feedback"]
    name = arm.robot.joint_names[1]
    assert fb["tracking_error"][name] == round(LIMIT + 0.05, 5) and fb["tracking_error_max"] > LIMIT
    assert fb["hold_reason"] == "tracking_error" and fb["age_ms"] is not None


def test_feedback_missing_a_commanded_joint_is_counted_not_used():
    """A RobotState without every commanded joint is unusable: counted, and it does not count as feedback."""
    arm = stage()
    msg = state(arm, arm.robot.neutral)
    msg["names"][0] = "someone_elses_joint"
    arm.feedback.offer(msg, int(100.0 * 1e9))
    assert run(arm, 1, 100.01)["reason"] == "no_feedback"
    assert arm.status()["feedback"]["unusable"] == 1


def test_ros2_joint_states_feed_the_monitor_over_zenoh():
    """A CDR sensor_msgs/JointState on the bridge key /teleop/arm0/joint_states reaches the monitor as feedback."""
    pytest.importorskip("rosbags")
    from teleopd.bus import DecodeCounters, open_session
    from teleopd.config import Ros2Config, ZenohConfig
    from teleopd.feedback import subscribe_joint_states
    from teleopd.ros2.messages import joint_state, typestore

    from .conftest import client_session, free_port, wait_for

    arm = stage()
    q = arm.robot.neutral + 0.1
    cdr = bytes(typestore().serialize_cdr(joint_state(
        {"stamp_ns": 5, "names": arm.robot.joint_names, "positions": list(q), "velocities": [0.0] * 6}),
        "sensor_msgs/msg/JointState"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon_side = open_session(ZenohConfig(listen=[endpoint]))
    counters = DecodeCounters()
    sub = subscribe_joint_states(daemon_side, Ros2Config(enabled=True, mode="bridge"), "arm0", arm.feedback, counters)
    robot_side = client_session(endpoint)
    try:
        def delivered():
            robot_side.put("teleop/arm0/joint_states", cdr)
            robot_side.put("teleop/arm0/joint_states", b"\x00\x01\x00\x00garbage")
            return arm.feedback.received and counters.snapshot().get("ros2")
        wait_for(delivered, 10, "the JointState")
    finally:
        sub.undeclare()
        robot_side.close()
        daemon_side.close()
    np.testing.assert_allclose(arm.feedback.measured(), q)
    assert arm.status()["feedback"]["driver"] == "ros2"

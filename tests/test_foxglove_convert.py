"""teleop messages as Foxglove messages: the arm's transforms match Pinocchio, images and scenes are well formed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from teleopd import messages
from teleopd.foxglove.convert import CameraPose, Converter, camera_transforms, depth_image, serialized
from teleopd.foxglove.robot import RobotModel
from teleopd.ik.model import Robot

from .frames import depth, skeleton


def chain_to(model: RobotModel, link: str, names, q) -> np.ndarray:
    """4x4 pose of `link` in the root frame from the model's parent -> child transforms."""
    local = {child: (parent, t, r) for parent, child, t, r in model.local_transforms(names, q)}
    pose = np.eye(4)
    while link in local:
        parent, t, r = local[link]
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = r.as_matrix(), t
        pose = step @ pose
        link = parent
    return pose


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_transforms_put_the_tool_where_pinocchio_does(seed):
    """Chaining the joint transforms to tool0 gives Pinocchio's forward kinematics of the same posture."""
    robot = Robot.load()
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper)
    model = RobotModel("arm0", robot.urdf_text)
    pose = chain_to(model, "tool0", robot.joint_names, list(q))
    position, rotation = robot.fk(q)
    np.testing.assert_allclose(pose[:3, 3], position, atol=1e-9)
    np.testing.assert_allclose(pose[:3, :3], rotation, atol=1e-9)


def test_model_scene_has_every_link_with_visuals():
    """The shipped arm's visuals become one frame-locked entity per link, in frames <robot_id>/<link>."""
    robot = Robot.load()
    model = RobotModel("arm0", robot.urdf_text)
    assert "base_link" in model._visuals and "link_1" in model._visuals
    name, encoding, _, message_encoding, data = serialized(model.scene(0))
    assert (name, encoding, message_encoding) == ("foxglove.SceneUpdate", "protobuf", "protobuf")
    assert b"arm0/base_link" in data and b"arm0/link_6" in data


def test_depth_is_16uc1_millimetres():
    """RawImage carries the depth pixels unchanged, little-endian uint16, step = 2 * width."""
    msg = messages.decode(messages.encode(depth(3)))
    image = depth_image(msg)
    name, _, _, _, data = serialized(image)
    assert name == "foxglove.RawImage"
    assert msg["depth"].astype("<u2").tobytes() in data and b"16UC1" in data and b"kinect0/optical" in data


def test_camera_optical_frame_looks_along_the_body_x_axis():
    """REP-103: the optical z axis (forward) is the camera body's x axis, optical y (down) its -z."""
    from teleopd.foxglove.convert import OPTICAL

    np.testing.assert_allclose(OPTICAL.apply([0, 0, 1]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(OPTICAL.apply([0, 1, 0]), [0, 0, -1], atol=1e-12)
    assert serialized(camera_transforms("kinect0", CameraPose(), 0))[0] == "foxglove.FrameTransforms"


def test_converter_topics():
    """Depth, camera info, skeleton, hand (JSON + box), joint commands (JSON, JointStates, /tf once a URDF is set)."""
    c = Converter()
    out = {}
    for m in (depth(1), skeleton(1)):
        d = messages.decode(messages.encode(m))
        out.update(c.convert(d["schema"], d, 0))
    hand = messages.make("teleop.HandState", sensor_id="kinect0", seq=1, stamp_ns=1, body_id=1, hand="right",
                         raw="closed", p_closed=0.9, filtered="closed", box=[300, 200, 340, 240], depth_m=2.0)
    out.update(c.convert("teleop.HandState", hand, 0))
    cmd = messages.make("teleop.JointCommand", robot_id="arm0", seq=1, stamp_ns=1,
                        source={"sensor_id": "kinect0", "seq": 1, "stamp_ns": 1}, names=["joint_1"], positions=[0.3],
                        velocities=[0.0], target=[0.3, 0, 0.3], reachable=True, ik_error_m=0.0, mode="mirror",
                        state="tracking")
    assert "/tf" not in dict(c.convert("teleop.JointCommand", cmd, 0))  # no URDF yet: no arm transforms
    c.set_urdf("arm0", Robot.load().urdf_text, 0)
    out.update(c.convert("teleop.JointCommand", cmd, 0))
    kinds = {t: serialized(p)[0] for t, p in out.items()}
    assert kinds == {"/kinect0/depth": "foxglove.RawImage", "/kinect0/camera_info": "foxglove.CameraCalibration",
                     "/tf": "foxglove.FrameTransforms", "/kinect0/skeleton": "foxglove.SceneUpdate",
                     "/kinect0/hand": "teleop.HandState", "/kinect0/hand_box": "foxglove.SceneUpdate",
                     "/arm0/joint_command": "teleop.JointCommand", "/arm0/joint_states": "foxglove.JointStates"}
    assert json.loads(serialized(out["/kinect0/hand"])[4])["filtered"] == "closed"


def test_measured_state_drives_the_arm_while_fresh():
    """A RobotState's positions drive /tf; JointCommands take over only once it is 0.5 s old."""
    c = Converter()
    c.set_urdf("arm0", Robot.load().urdf_text, 0)
    state = {"schema": "teleop.RobotState", "robot_id": "arm0", "seq": 1, "stamp_ns": 5, "names": ["joint_1"],
             "positions": [0.1], "velocities": [0.0], "state": "ok", "message": ""}
    cmd = messages.make("teleop.JointCommand", robot_id="arm0", seq=1, stamp_ns=6,
                        source={"sensor_id": "kinect0", "seq": 1, "stamp_ns": 1}, names=["joint_1"], positions=[0.3],
                        velocities=[0.0], target=[0.3, 0, 0.3], reachable=True, ik_error_m=0.0, mode="mirror",
                        state="tracking")
    measured = dict(c.convert("teleop.RobotState", state, 1_000_000_000))
    assert "/tf" in measured and "/arm0/measured_joint_states" in measured
    assert "/tf" not in dict(c.convert("teleop.JointCommand", cmd, 1_200_000_000))
    assert "/tf" in dict(c.convert("teleop.JointCommand", cmd, 1_600_000_000))


def test_camera_pose_parse():
    """x,y,z,yaw_deg; anything else is refused with the reason."""
    assert CameraPose.parse("1,2,3,90") == CameraPose(1, 2, 3, 90)
    with pytest.raises(ValueError, match="expected x,y,z,yaw_deg"):
        CameraPose.parse("1,2,3")


def layout_topics(node) -> set[str]:
    """Every topic a Foxglove layout names (topic keys, image/calibration topics, message paths)."""
    found: set[str] = set()
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "topics" and isinstance(value, dict):
                found |= set(value)
            elif key in ("imageTopic", "calibrationTopic", "topicPath", "value") and isinstance(value, str):
                found.add(value.split(".", 1)[0])
            else:
                found |= layout_topics(value)
    elif isinstance(node, list):
        for item in node:
            found |= layout_topics(item)
    return found


def test_layout_opens_topics_the_converter_produces():
    """deploy/foxglove-layout.json names only topics `teleopd foxglove` publishes for kinect0/arm0/teleopd0."""
    from .conftest import ROOT

    layout = json.loads((ROOT / "deploy" / "foxglove-layout.json").read_text())
    c = Converter()
    topics = {t for t, _ in c.set_urdf("arm0", Robot.load().urdf_text, 0)}
    for m in (depth(1), skeleton(1)):
        d = messages.decode(messages.encode(m))
        topics |= {t for t, _ in c.convert(d["schema"], d, 0)}
    hand = messages.make("teleop.HandState", sensor_id="kinect0", seq=1, stamp_ns=1, body_id=1, hand="right",
                         raw="open", p_closed=0.1, filtered="open", box=[300, 200, 340, 240], depth_m=2.0)
    event = messages.make("teleop.GestureEvent", sensor_id="kinect0", seq=1, stamp_ns=1, body_id=1, label="stop",
                          confidence=0.99, scores={"stop": 0.99})
    status = messages.make("teleop.Status", daemon_id="teleopd0", stamp_ns=1, uptime_s=1.0, counters={},
                           latency_ms={}, bindings=[])
    state = {"robot_id": "arm0", "seq": 1, "stamp_ns": 1, "names": ["joint_1"], "positions": [0.0], "velocities": [0.0]}
    cmd = messages.make("teleop.JointCommand", robot_id="arm0", seq=1, stamp_ns=1,
                        source={"sensor_id": "kinect0", "seq": 1, "stamp_ns": 1}, names=["joint_1"], positions=[0.3],
                        velocities=[0.0], target=[0.3, 0, 0.3], reachable=True, ik_error_m=0.0, mode="mirror",
                        state="tracking")
    for schema, msg in (("teleop.HandState", hand), ("teleop.GestureEvent", event), ("teleop.Status", status),
                        ("teleop.RobotState", state), ("teleop.JointCommand", cmd)):
        topics |= {t for t, _ in c.convert(schema, msg, 0)}
    assert layout_topics(layout) <= topics, layout_topics(layout) - topics

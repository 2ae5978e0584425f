"""Lifting colour landmarks to the 20 joints: depth patches, holes, edges, occluders, confidence, ids, the wire."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from teleopd import messages
from teleopd.sensorhost.host import skeleton_message
from teleopd.sensorhost.lifting import INFERRED, JOINT_SOURCES, BodyIds, Landmarks, RegisteredDepth, lift

from .conftest import ROOT

K = {"fx": 600.0, "fy": 600.0, "cx": 320.0, "cy": 240.0}
W, H = 640, 480
BODY_Z = 2.0


def _standing() -> Landmarks:
    """A person facing the camera: landmarks placed as a body at 2 m would project."""
    xy = np.zeros((33, 2))
    pts = {0: (320, 120), 7: (335, 120), 8: (305, 120), 11: (370, 180), 12: (270, 180), 13: (390, 250),
           14: (250, 250), 15: (400, 310), 16: (240, 310), 17: (404, 322), 18: (236, 322), 19: (400, 326),
           20: (240, 326), 23: (345, 330), 24: (295, 330), 25: (345, 400), 26: (295, 400), 27: (345, 460),
           28: (295, 460), 29: (345, 470), 30: (295, 470), 31: (350, 472), 32: (290, 472)}
    for i, p in pts.items():
        xy[i] = p
    return Landmarks(xy, np.full(33, 0.99))


def _plane(z: float = BODY_Z) -> np.ndarray:
    return np.full((H, W), int(z * 1000), dtype=np.uint16)


def _ray(uv, z):
    return np.array([(uv[0] - K["cx"]) * z / K["fx"], (uv[1] - K["cy"]) * z / K["fy"], z])


def test_joint_is_the_back_projected_surface_pushed_in_by_its_radius():
    """On a flat body the right shoulder is its pixel's ray at the surface depth plus the part's radius."""
    joints, conf = lift(_standing(), RegisteredDepth(_plane(), K, np.eye(4)))
    radius = JOINT_SOURCES["shoulder_right"][1]
    np.testing.assert_allclose(joints["shoulder_right"], _ray((270, 180), BODY_Z + radius), atol=1e-3)
    assert conf["shoulder_right"] == pytest.approx(0.99)


def test_points_are_moved_into_the_depth_camera_frame():
    """A colour-to-depth extrinsic (3 cm baseline, 5 degree tilt) is applied to every joint."""
    a = np.radians(5)
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    T[:3, 3] = [0.03, 0.0, 0.0]
    plain, _ = lift(_standing(), RegisteredDepth(_plane(), K, np.eye(4)))
    moved, _ = lift(_standing(), RegisteredDepth(_plane(), K, T))
    for name in ("head", "hand_left", "knee_right"):
        np.testing.assert_allclose(moved[name], T[:3, :3] @ plain[name] + T[:3, 3], atol=1e-9)


def test_hand_is_the_palm_centre():
    """hand_right projects to the mean of the wrist, pinky and index landmarks."""
    lm = _standing()
    joints, _ = lift(lm, RegisteredDepth(_plane(), K, np.eye(4)))
    x, y, z = joints["hand_right"]
    np.testing.assert_allclose([K["fx"] * x / z + K["cx"], K["fy"] * y / z + K["cy"]],
                               lm.xy[[16, 18, 20]].mean(axis=0), atol=1e-6)


def test_a_hole_under_a_joint_is_bridged_by_a_wider_patch():
    """No readings within the small patch: the wider patch still measures the joint."""
    depth = _plane()
    depth[305:316, 395:406] = 0  # around the left wrist (400, 310)
    joints, conf = lift(_standing(), RegisteredDepth(depth, K, np.eye(4)))
    assert joints["wrist_left"][2] == pytest.approx(BODY_Z + JOINT_SOURCES["wrist_left"][1], abs=1e-3)
    assert conf["wrist_left"] > INFERRED


def test_background_past_an_edge_is_ignored():
    """A wrist at 1.8 m whose patch also sees the wall at 4 m takes the wrist's depth."""
    depth = _plane()
    depth[:, :242] = 4000  # the wall, just left of the right wrist (240, 310)
    depth[290:340, 238:246] = 1800  # the forearm and hand, 20 cm in front of the body
    lm = _standing()
    joints, conf = lift(lm, RegisteredDepth(depth, K, np.eye(4)))
    surface = joints["wrist_right"][2] - JOINT_SOURCES["wrist_right"][1]
    assert surface == pytest.approx(1.8, abs=0.01)


def test_an_occluder_in_front_is_rejected_and_the_joint_inferred():
    """A table 0.6 m in front of the body covering the left wrist: its depth is not the wrist's."""
    depth = _plane()
    depth[300:480, 380:480] = 1400
    joints, conf = lift(_standing(), RegisteredDepth(depth, K, np.eye(4)))
    elbow_surface = joints["elbow_left"][2] - JOINT_SOURCES["elbow_left"][1]
    assert joints["wrist_left"][2] - JOINT_SOURCES["wrist_left"][1] == pytest.approx(elbow_surface, abs=1e-6)
    assert conf["wrist_left"] <= INFERRED


def test_a_landmark_outside_the_image_is_unseen():
    """Feet below the image border get confidence 0."""
    lm = _standing()
    lm.xy[[29, 31]] = (345, 520)
    _, conf = lift(lm, RegisteredDepth(_plane(), K, np.eye(4)))
    assert conf["foot_left"] == 0.0 and conf["foot_right"] > 0.9


def test_no_torso_depth_means_no_body():
    """Without any reading at the shoulders or hips nothing is lifted."""
    assert lift(_standing(), RegisteredDepth(np.zeros((H, W), np.uint16), K, np.eye(4))) is None


def test_body_ids_are_stable_and_renewed():
    """One id while tracked; a new one after a long gap or a jump to another place."""
    ids = BodyIds(max_gap=3, max_jump_m=0.5)
    first = [ids.assign([0.0, 0.0, 2.0 + 0.01 * k]) for k in range(5)]
    assert len(set(first)) == 1
    assert ids.assign(None) is None and ids.assign([0.0, 0.0, 2.05]) == first[0]  # a short gap keeps it
    for _ in range(4):
        ids.assign(None)
    after_gap = ids.assign([0.0, 0.0, 2.05])
    jumped = ids.assign([1.5, 0.0, 2.05])
    assert len({first[0], after_gap, jumped}) == 3


def _message():
    joints, conf = lift(_standing(), RegisteredDepth(_plane(), K, np.eye(4)))
    return skeleton_message("rs0", 7, 123, [{"body_id": 1, "joints": joints, "confidence": conf}])


def test_confidence_travels_on_the_skeleton_frame():
    """The per-joint confidence survives encode/decode and validates against the JSON Schema."""
    msg = _message()
    back = messages.decode(messages.encode(msg), expect="teleop.SkeletonFrame")
    assert back["bodies"][0]["confidence"] == msg["bodies"][0]["confidence"]
    schema = json.loads((ROOT / "schemas" / "SkeletonFrame.schema.json").read_text())
    jsonschema.validate(msg, schema)
    assert schema == json.loads((ROOT / "teleopd" / "schemas" / "SkeletonFrame.schema.json").read_text())


def test_a_frame_without_confidence_still_decodes():
    """Readers ignore the field when absent (v stays 1)."""
    msg = _message()
    del msg["bodies"][0]["confidence"]
    assert "confidence" not in messages.decode(messages.encode(msg))["bodies"][0]


@pytest.mark.parametrize("bad", [{"hand_right": 1.5}, {"hand_right": float("nan")}, {"elbow": 0.5}, [0.5]])
def test_bad_confidence_is_rejected(bad):
    """Out of range, NaN, an unknown joint or a non-map: a MessageError naming the field."""
    msg = _message()
    msg["bodies"][0]["confidence"] = bad
    with pytest.raises(messages.MessageError) as e:
        messages.decode(messages.encode(msg))
    assert "confidence" in str(e.value)


def test_device_clock_keeps_device_intervals_in_unix_time():
    """Unix stamps advance exactly by the device's intervals, anchored near now; a jump back re-anchors."""
    import time

    from teleopd.sensorhost.capture import DeviceClock

    clock = DeviceClock()
    a, b = clock.unix_ns(5_000_000_000), clock.unix_ns(5_033_333_333)
    assert b - a == 33_333_333 and abs(a - time.time_ns()) < 1e9
    assert abs(clock.unix_ns(1_000) - time.time_ns()) < 1e9  # the device restarted its clock

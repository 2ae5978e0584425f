"""Invariant mapping (paper 1 §3.2, eq. 1): invariances, sign conventions, mirrored left hand, rejections."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleopd.config import MappingConfig
from teleopd.mapping import DegenerateSkeleton, hand_coordinates, hand_goal, torso_basis

CFG = MappingConfig(mode="direct", omega_x=0.4, omega_y=0.3, omega_z=0.5, delta_z=0.35, offset_x=0.0, offset_y=0.0)
NAMES = ("spine", "shoulder_center", "shoulder_left", "shoulder_right", "elbow_right", "hand_right",
         "elbow_left", "hand_left")  # fmt: skip

finite = st.floats(-1.0, 1.0, allow_nan=False)
unit3 = st.tuples(finite, finite, finite).filter(lambda v: 0.1 < math.hypot(*v))


def _dir(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@st.composite
def skeletons(draw):
    """A plausible skeleton in a body frame (x forward, y left, z up), before any rigid motion."""
    half_width = draw(st.floats(0.12, 0.25))
    torso = draw(st.floats(0.2, 0.5))
    tilt = draw(st.floats(-0.3, 0.3))  # shoulders not quite perpendicular to the spine
    j = {"spine": np.zeros(3), "shoulder_center": np.array([0.0, 0.0, torso])}
    across = np.array([0.0, math.cos(tilt), math.sin(tilt)]) * half_width
    j["shoulder_left"] = j["shoulder_center"] + across
    j["shoulder_right"] = j["shoulder_center"] - across
    for side in ("left", "right"):
        upper, fore = draw(st.floats(0.2, 0.4)), draw(st.floats(0.2, 0.4))
        j[f"elbow_{side}"] = j[f"shoulder_{side}"] + upper * _dir(draw(unit3))
        j[f"hand_{side}"] = j[f"elbow_{side}"] + fore * _dir(draw(unit3))
    return j


@st.composite
def rigid_motions(draw):
    q = _dir(draw(st.tuples(finite, finite, finite, finite).filter(lambda v: 0.1 < math.hypot(*v))))
    w, x, y, z = q
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip
    shift = np.array(draw(st.tuples(*(st.floats(-5.0, 5.0),) * 3)))
    return rot, shift


def _moved(joints, rot, shift):
    return {k: rot @ v + shift for k, v in joints.items()}


@settings(max_examples=300, deadline=None)
@given(skeletons(), rigid_motions(), st.sampled_from(["right", "left"]), st.sampled_from(["direct", "mirror"]))
def test_goal_is_invariant_under_rigid_motions(joints, motion, side, mode):
    before = hand_goal(joints, CFG, side, mode)
    after = hand_goal(_moved(joints, *motion), CFG, side, mode)
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(skeletons(), rigid_motions(), st.floats(0.5, 2.0), st.sampled_from(["right", "left"]))
def test_goal_is_invariant_to_arm_length(joints, motion, scale, side):
    before = hand_goal(joints, CFG, side)
    longer = dict(joints)
    shoulder = joints[f"shoulder_{side}"]
    for name in (f"elbow_{side}", f"hand_{side}"):
        longer[name] = shoulder + scale * (joints[name] - shoulder)
    np.testing.assert_allclose(hand_goal(_moved(longer, *motion), CFG, side), before, rtol=0, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(skeletons(), rigid_motions())
def test_left_hand_is_the_mirror_image_of_the_right(joints, motion):
    # Reflect through the sagittal plane (y -> -y in the body frame) and swap the sides' labels.
    flip = np.diag([1.0, -1.0, 1.0])
    swap = {"left": "right", "right": "left"}
    mirrored = {}
    for name, x in joints.items():
        base, _, side = name.partition("_")
        mirrored[f"{base}_{swap[side]}" if side in swap else name] = flip @ x
    np.testing.assert_allclose(
        hand_goal(_moved(mirrored, *motion), CFG, "left"), hand_goal(joints, CFG, "right"), rtol=0, atol=1e-9
    )


@given(skeletons())
def test_coordinates_reconstruct_the_normalized_hand_vector(joints):
    n, h, v = torso_basis(joints)
    u1, u2, u3 = hand_coordinates(joints, "right")
    arm = np.linalg.norm(joints["elbow_right"] - joints["shoulder_right"]) + np.linalg.norm(
        joints["hand_right"] - joints["elbow_right"]
    )
    np.testing.assert_allclose(u1 * n + u2 * h + u3 * v, (joints["hand_right"] - joints["shoulder_right"]) / arm,
                               atol=1e-12)  # fmt: skip
    assert abs(n @ h) < 1e-12 and abs(n @ v) < 1e-12


def _facing_camera(hand_offset):
    """A user 2 m in front of a camera (optical frame: x right, y down, z forward), facing it."""
    j = {
        "spine": np.array([0.0, 0.0, 2.0]),
        "shoulder_center": np.array([0.0, -0.35, 2.0]),
        "shoulder_left": np.array([0.18, -0.35, 2.0]),  # the user's left is the camera's right
        "shoulder_right": np.array([-0.18, -0.35, 2.0]),
        "elbow_right": np.array([-0.2, -0.05, 2.0]),
    }
    j["hand_right"] = j["shoulder_right"] + np.asarray(hand_offset, dtype=float)
    j["elbow_right"] = 0.5 * (j["shoulder_right"] + j["hand_right"])  # straight arm
    return j


def test_signs_in_the_camera_optical_frame():
    n, h, v = torso_basis(_facing_camera([0.0, 0.6, 0.0]))
    np.testing.assert_allclose(n, [0, 0, -1], atol=1e-12)  # forward: towards the camera
    np.testing.assert_allclose(h, [1, 0, 0], atol=1e-12)  # left: camera right
    np.testing.assert_allclose(v, [0, -1, 0], atol=1e-12)  # up: camera -y
    down = hand_goal(_facing_camera([0.0, 0.6, 0.0]), CFG)
    up = hand_goal(_facing_camera([0.0, -0.6, 0.0]), CFG)
    np.testing.assert_allclose(down, [0, 0, CFG.delta_z - CFG.omega_z], atol=1e-12)
    np.testing.assert_allclose(up, [0, 0, CFG.delta_z + CFG.omega_z], atol=1e-12)  # raise hand: gripper up
    forward = _facing_camera([0.0, 0.0, -0.6])  # reach towards the camera
    assert hand_goal(forward, CFG, mode="direct")[0] == pytest.approx(CFG.omega_x)
    assert hand_goal(forward, CFG, mode="mirror")[0] == pytest.approx(-CFG.omega_x)
    left = _facing_camera([0.6, 0.0, 0.0])  # the user's left
    assert hand_goal(left, CFG, mode="direct")[1] == pytest.approx(CFG.omega_y)
    assert hand_goal(left, CFG, mode="mirror")[1] == pytest.approx(-CFG.omega_y)
    for mode in ("direct", "mirror"):  # eta never touches Z
        assert hand_goal(_facing_camera([0.0, -0.6, 0.0]), CFG, mode=mode)[2] == pytest.approx(0.85)


def test_offsets_shift_the_goal():
    cfg = MappingConfig(mode="direct", offset_x=0.3, offset_y=-0.1)
    base = hand_goal(_facing_camera([0.0, 0.6, 0.0]), MappingConfig(mode="direct", offset_x=0.0, offset_y=0.0))
    np.testing.assert_allclose(hand_goal(_facing_camera([0.0, 0.6, 0.0]), cfg), base + [0.3, -0.1, 0.0])


@pytest.mark.parametrize(
    "edit, reason",
    [
        ({"shoulder_center": [0.0, 0.0, 2.0]}, "spine and shoulder_center coincide"),
        ({"shoulder_left": [-0.18, -0.35, 2.0]}, "shoulder_left and shoulder_right coincide"),
        ({"shoulder_left": [0.0, -0.53, 2.0], "shoulder_right": [0.0, -0.17, 2.0]}, "aligned with the spine"),
        ({"elbow_right": [-0.18, -0.35, 2.0], "hand_right": [-0.18, -0.35, 2.0]}, "coincide"),
        ({"hand_right": [float("nan"), 0.0, 2.0]}, "hand_right is not a finite"),
        ({"spine": [0.0, float("inf"), 2.0]}, "spine is not a finite"),
    ],
)
def test_degenerate_skeletons_are_rejected_with_a_reason(edit, reason):
    joints = _facing_camera([0.0, 0.6, 0.0])
    joints.update({k: np.array(v) for k, v in edit.items()})
    with pytest.raises(DegenerateSkeleton, match=reason):
        hand_goal(joints, CFG)


def test_missing_joint_is_rejected():
    joints = _facing_camera([0.0, 0.6, 0.0])
    del joints["elbow_right"]
    with pytest.raises(DegenerateSkeleton, match="elbow_right is missing"):
        hand_goal(joints, CFG)


coords = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=500, deadline=None)
@given(st.lists(st.tuples(coords, coords, coords), min_size=len(NAMES), max_size=len(NAMES)),
       st.sampled_from(["right", "left"]))  # fmt: skip
def test_any_input_gives_a_finite_goal_or_a_rejection(points, side):
    joints = {name: np.array(p) for name, p in zip(NAMES, points)}
    try:
        goal = hand_goal(joints, CFG, side)
    except DegenerateSkeleton:
        return
    assert np.all(np.isfinite(goal))

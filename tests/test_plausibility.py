"""Physical bounds of sensor messages: what passes, and the kind and text of what does not."""

from __future__ import annotations

import re

import numpy as np
import pytest

from teleopd import messages
from teleopd.config import ConfigError, PlausibilityConfig, from_dict
from teleopd.plausibility import WITHHELD, Implausible, check
from teleopd.sim.stick import STANDING, depth, skeleton

CFG = PlausibilityConfig()


def skel(joints: dict | None = None, **kw) -> dict:
    return messages.decode(messages.encode(skeleton(1, joints, **kw)))


def depth_msg(width: int = 640, height: int = 480, **intrinsics) -> dict:
    k = {"fx": 580.0, "fy": 580.0, "cx": (width - 1) / 2, "cy": (height - 1) / 2, **intrinsics}
    return messages.decode(
        messages.encode(messages.depth_frame("kinect0", 1, 0, np.zeros((height, width), np.uint16), k))
    )


def moved(f) -> dict:
    return {name: tuple(f(np.array(p, dtype=float))) for name, p in STANDING.items()}


def kind_of(msg: dict, cfg: PlausibilityConfig = CFG) -> str | None:
    try:
        check(msg, cfg)
    except Implausible as e:
        return e.kind
    return None


def test_a_standing_adult_and_the_test_depth_frame_pass():
    """The reference skeleton and a 640×480 f=580 frame are plausible."""
    assert kind_of(skel()) is None
    assert kind_of(messages.decode(messages.encode(depth(1)))) is None


@pytest.mark.parametrize("size,f", [((640, 480), 580.0), ((848, 480), 425.0), ((640, 576), 504.0), ((1280, 720), 640.0),
                                    ((512, 424), 365.0), ((8, 8), 7.0)])
def test_other_sensors_intrinsics_pass(size, f):
    """Kinect v1/v2, RealSense, Azure Kinect and a tiny test image: the band is a field of view, not a pixel count."""
    assert kind_of(depth_msg(*size, fx=f, fy=f)) is None


def test_a_small_child_passes():
    """A body scaled to 0.55 of the adult (about a 1 m child) at 1.5 m is human."""
    assert kind_of(skel(moved(lambda p: np.array([0.55 * p[0], 0.55 * p[1], 1.5])))) is None


@pytest.mark.parametrize("joints,text", [
    (moved(lambda p: np.array([p[0], p[1], -1e12])), "z = -1e+12 m"),
    ({**STANDING, "hip_center": (1e30, 1e30, 1e30)}, "hip_center: z = 1e+30 m"),
    (moved(lambda p: np.array([p[0] * 1e6, p[1] * 1e6, p[2]])), "beyond ±8.0 m"),
    (moved(lambda p: np.array([p[0], p[1], p[2] - 1.95])), "z = 0.05 m"),
    (moved(lambda p: np.array([p[0], p[1], p[2] + 20.0])), "z = 22 m"),
])
def test_joints_outside_the_sensors_range_are_joint_range(joints, text):
    """Bodies absurdly far or scaled, behind or too far from the sensor: kind joint_range, the joint named."""
    with pytest.raises(Implausible, match=re.escape(text)) as e:
        check(skel(joints), CFG)
    assert e.value.kind == "joint_range"


def test_a_giant_is_bone_length():
    """A body twice an adult's size: the longest bone is named."""
    with pytest.raises(Implausible, match="bone hip_left-knee_left") as e:
        check(skel(moved(lambda p: np.array([2.2 * p[0], 2.2 * p[1], p[2]]))), CFG)
    assert e.value.kind == "bone_length"


@pytest.mark.parametrize("joints", [
    {name: (0.1, 0.2, 2.0) for name in STANDING},  # all joints in one point
    {**STANDING, "elbow_right": STANDING["shoulder_right"]},  # one zero-length bone
    moved(lambda p: np.array([0.05 * p[0], 0.05 * p[1], 2.0])),  # a 9 cm doll
])
def test_collapsed_bodies_are_degenerate_body(joints):
    """Coincident joints or a torso too small to be human: kind degenerate_body."""
    assert kind_of(skel(joints)) == "degenerate_body"


def test_one_bad_body_among_several_is_withheld():
    """Sixteen bodies, the last one absurd: that body is taken out and named, its id kept; the others go on."""
    bodies = {i: STANDING for i in range(15)} | {99: moved(lambda p: p * 1e6)}
    msg = messages.decode(messages.encode(messages.skeleton_frame("kinect0", 1, 0, bodies)))
    (error,) = check(msg, CFG)
    assert error.kind == "joint_range" and re.search(r"bodies\[15\] \(body_id 99\)", str(error))
    assert [b["body_id"] for b in msg["bodies"]] == list(range(15))
    assert msg[WITHHELD] == [99]


def test_every_body_implausible_refuses_the_message():
    """Two absurd bodies and no other: the message is refused with the first one's reason."""
    bodies = {1: moved(lambda p: p * 1e6), 2: {name: (0.1, 0.2, 2.0) for name in STANDING}}
    msg = messages.decode(messages.encode(messages.skeleton_frame("kinect0", 1, 0, bodies)))
    with pytest.raises(Implausible, match=r"bodies\[0\] \(body_id 1\)") as e:
        check(msg, CFG)
    assert e.value.kind == "joint_range"


def test_plausible_message_is_left_as_it_is():
    """Nothing withheld: the message keeps its bodies and gains no key."""
    msg = skel()
    assert check(msg, CFG) == [] and WITHHELD not in msg and len(msg["bodies"]) == 1


@pytest.mark.parametrize("intrinsics,kind", [
    ({"cx": 1e300}, "principal_point"), ({"cy": -1.0}, "principal_point"), ({"cx": 641.0}, "principal_point"),
    ({"fx": 1e-3}, "focal_length"), ({"fy": 1e6}, "focal_length"), ({"fx": 50.0}, "focal_length"),
])
def test_absurd_intrinsics(intrinsics, kind):
    """Principal point outside the image, or a focal length giving a field of view outside [20, 150]°."""
    assert kind_of(depth_msg(**intrinsics)) == kind


def test_disabled_bounds_pass_everything():
    """enabled = false: nothing is judged."""
    off = PlausibilityConfig(enabled=False)
    assert kind_of(skel(moved(lambda p: p * 1e6)), off) is None
    assert kind_of(depth_msg(cx=1e300), off) is None


def test_other_messages_pass():
    """Only sensor inputs are judged."""
    assert kind_of(messages.make("teleop.Status", daemon_id="d", stamp_ns=0, uptime_s=0.0, counters={},
                                 latency_ms={}, bindings=[])) is None


def test_config_section_is_checked():
    """[plausibility] lives in the typed config; an inverted range names the section."""
    assert from_dict({"plausibility": {"max_depth_m": 6.0}}).plausibility.max_depth_m == 6.0
    with pytest.raises(ConfigError, match="plausibility"):
        from_dict({"plausibility": {"min_depth_m": 5.0, "max_depth_m": 1.0}})
    with pytest.raises(ConfigError, match="plausibility.nope"):
        from_dict({"plausibility": {"nope": 1}})


def test_simulated_people_pass():
    """Two simulated people moving for 2 s (bones with tracker noise, a hand close to its wrist): none refused."""
    from teleopd.sim.scenarios import play

    for i, (frame, _, _) in enumerate(play("two_people", seed=1)):
        if i == 60:
            break
        msg = messages.skeleton_frame("kinect0", i, 0, {b["body_id"]: b["joints"] for b in frame.bodies})
        assert kind_of(messages.decode(messages.encode(msg))) is None, i

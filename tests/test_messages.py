"""The wire contract: round trips, JSON Schema agreement, and rejection of malformed payloads."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleopd import messages

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
ident = st.text(st.characters(min_codepoint=33, max_codepoint=126, blacklist_characters="/*$?#"), min_size=1,
                max_size=20)
seq = st.integers(0, 2**64 - 1)
stamp = st.integers(-(2**63), 2**63 - 1)
prob = st.floats(0.0, 1.0)
vec3 = st.lists(finite, min_size=3, max_size=3)
source = st.fixed_dictionaries({"sensor_id": ident, "seq": seq, "stamp_ns": stamp})


def schema_for(name: str) -> dict:
    return json.loads((SCHEMAS / f"{name.removeprefix('teleop.')}.schema.json").read_text())


def to_json_compatible(msg: dict) -> dict:
    """JSON Schema has no bytes type: stand in a string for binary fields."""
    return {k: ("<bin>" if isinstance(v, bytes) else v) for k, v in msg.items() if k not in ("depth", "image")}


@st.composite
def depth_frames(draw):
    w, h = draw(st.integers(1, 32)), draw(st.integers(1, 32))
    img = np.array(draw(st.lists(st.integers(0, 65535), min_size=w * h, max_size=w * h)), dtype=np.uint16)
    intr = {"fx": draw(st.floats(1.0, 2000.0)), "fy": draw(st.floats(1.0, 2000.0)), "cx": draw(finite),
            "cy": draw(finite)}
    return messages.depth_frame(draw(ident), draw(seq), draw(stamp), img.reshape(h, w), intr)


@st.composite
def skeleton_frames(draw):
    n = draw(st.integers(0, 3))
    bodies = {draw(st.integers(0, 2**31 - 1)): {j: draw(vec3) for j in messages.JOINT_NAMES} for _ in range(n)}
    return messages.skeleton_frame(draw(ident), draw(seq), draw(stamp), bodies)


def stamped(schema: str, **fields):
    return st.fixed_dictionaries({"schema": st.just(schema), "v": st.just(1), "seq": seq, "stamp_ns": stamp,
                                  **fields})


hand_states = stamped("teleop.HandState", sensor_id=ident, body_id=st.integers(0, 2**31 - 1),
                      hand=st.sampled_from(["right", "left"]), raw=st.sampled_from(messages.HAND_STATES),
                      p_closed=prob, filtered=st.sampled_from(messages.HAND_STATES))
gesture_events = stamped("teleop.GestureEvent", sensor_id=ident, body_id=st.integers(0, 2**31 - 1),
                         label=st.sampled_from(messages.GESTURES), confidence=prob,
                         scores=st.fixed_dictionaries({g: prob for g in messages.GESTURES}))
joint_commands = st.integers(1, 8).flatmap(lambda n: stamped(
    "teleop.JointCommand", robot_id=ident, source=source,
    names=st.lists(ident, min_size=n, max_size=n), positions=st.lists(finite, min_size=n, max_size=n),
    velocities=st.lists(finite, min_size=n, max_size=n), target=vec3, reachable=st.booleans(),
    ik_error_m=st.floats(0, 10), mode=st.sampled_from(messages.MODES), state=st.sampled_from(messages.ROBOT_STATES)))
gripper_commands = stamped("teleop.GripperCommand", robot_id=ident, source=source,
                           command=st.sampled_from(["open", "closed"]), p_closed=prob)

robot_states = st.integers(1, 8).flatmap(lambda n: stamped(
    "teleop.RobotState", robot_id=ident, driver=st.sampled_from(["mujoco", "piper", "ur", "xarm"]),
    names=st.lists(ident, min_size=n, max_size=n), positions=st.lists(finite, min_size=n, max_size=n),
    velocities=st.lists(finite, min_size=n, max_size=n), efforts=st.lists(finite, min_size=n, max_size=n),
    gripper=st.fixed_dictionaries({"position": prob}, optional={"command": st.sampled_from(["open", "closed"])}),
    source=st.fixed_dictionaries({"seq": seq, "stamp_ns": stamp}), state=st.sampled_from(messages.DRIVER_STATES),
    message=st.text(max_size=40)))

ALL = st.one_of(depth_frames(), skeleton_frames(), hand_states, gesture_events, joint_commands, gripper_commands,
                robot_states)


@settings(max_examples=300, deadline=None)
@given(ALL)
def test_round_trip_and_schema(msg):
    decoded = messages.decode(messages.encode(msg))
    for key, value in msg.items():
        assert decoded[key] == value, key
    jsonschema.validate(to_json_compatible(decoded), schema_for(msg["schema"]))


@settings(max_examples=100, deadline=None)
@given(depth_frames())
def test_depth_view_matches_data(msg):
    decoded = messages.decode(messages.encode(msg))
    assert decoded["depth"].shape == (msg["height"], msg["width"])
    assert decoded["depth"].tobytes() == msg["data"]


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=2000))
def test_random_bytes_never_escape_as_other_errors(payload):
    try:
        messages.decode(payload)
    except messages.MessageError as e:
        assert e.kind and str(e)


BASE = messages.skeleton_frame("kinect0", 1, 5, {1: {j: [0.0, 0.0, 2.0] for j in messages.JOINT_NAMES}})


@pytest.mark.parametrize("mutate, kind, field", [
    (lambda m: m.update(v=2), "version", "v"),
    (lambda m: m.update(seq=-1), "range", "seq"),
    (lambda m: m.update(seq=1.5), "type", "seq"),
    (lambda m: m.update(sensor_id=""), "range", "sensor_id"),
    (lambda m: m.pop("bodies"), "missing", "bodies"),
    (lambda m: m["bodies"][0]["joints"].update(hand_right=[float("inf"), 0, 1]), "nan", "hand_right"),
    (lambda m: m["bodies"][0]["joints"].update(hand_right=[0, 1]), "range", "hand_right"),
    (lambda m: m["bodies"][0]["joints"].pop("head"), "missing", "head"),
    (lambda m: m["bodies"][0]["joints"].update(tail=[0, 0, 1]), "range", "tail"),
    (lambda m: m.update(bodies=[m["bodies"][0]] * 17), "range", "bodies"),
    (lambda m: m.update(schema="teleop.DepthFrame"), "missing", "width"),
])
def test_bad_skeleton_names_the_field(mutate, kind, field):
    msg = msgpack.unpackb(messages.encode(BASE))
    mutate(msg)
    with pytest.raises(messages.MessageError) as err:
        messages.decode(messages.encode(msg))
    assert err.value.kind == kind
    assert field in str(err.value)


def test_depth_dimensions_checked_before_allocation():
    msg = messages.depth_frame("kinect0", 1, 1, np.zeros((2, 2), np.uint16), {"fx": 1, "fy": 1, "cx": 0, "cy": 0})
    msg.update(width=100000, height=100000)
    with pytest.raises(messages.MessageError, match="width") as err:
        messages.decode(messages.encode(msg))
    assert err.value.kind == "range"
    msg.update(width=3, height=2)
    with pytest.raises(messages.MessageError, match="data") as err:
        messages.decode(messages.encode(msg))
    assert err.value.kind == "size"


def test_robot_state_lengths_must_match_its_names():
    """A RobotState with fewer efforts than names is refused, naming the field (kind range)."""
    msg = messages.make("teleop.RobotState", robot_id="arm0", seq=1, stamp_ns=1, driver="mujoco", names=["a", "b"],
                        positions=[0.0, 0.0], velocities=[0.0, 0.0], efforts=[0.0], state="ok", message="")
    with pytest.raises(messages.MessageError, match="efforts") as err:
        messages.decode(messages.encode(msg))
    assert err.value.kind == "range"


def test_expected_schema_enforced_per_key():
    with pytest.raises(messages.MessageError, match="expected teleop.DepthFrame") as err:
        messages.decode(messages.encode(BASE), expect="teleop.DepthFrame")
    assert err.value.kind == "schema"


def test_every_message_type_has_a_schema_file():
    for schema in messages.RECORDS:
        path = SCHEMAS / f"{schema.removeprefix('teleop.')}.schema.json"
        assert path.exists(), path
        jsonschema.Draft202012Validator.check_schema(json.loads(path.read_text()))


def test_encoding_string():
    assert messages.encoding("teleop.DepthFrame") == "application/msgpack;teleop.DepthFrame/1"


def _paths(x, prefix=()):
    """Every path into a decoded message (dict keys, list indices), the root included."""
    yield prefix
    items = x.items() if type(x) is dict else enumerate(x) if type(x) is list else ()
    for k, v in items:
        yield from _paths(v, (*prefix, k))


# Fresh containers (st.builds, not st.just): a mutation below may write into a value drawn earlier.
ODD_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2**65, 2**65), st.floats(allow_nan=True),
                       st.text(max_size=3), st.binary(max_size=3), st.builds(list), st.builds(dict),
                       st.lists(st.floats(allow_nan=True), max_size=4),
                       st.dictionaries(st.sampled_from(["x", "head", "body_id"]), st.integers(), max_size=2))


@settings(max_examples=1500, deadline=None)
@given(skeleton_frames(), st.data())
def test_skeleton_fast_path_agrees_with_the_general_check(msg, data):
    """The SkeletonFrame fast path accepts only what the general check accepts, with the same result."""
    assert messages._skeleton_fast(msgpack.unpackb(messages.encode(msg))) is not None  # it takes the valid ones
    raw = msgpack.unpackb(messages.encode(msg))
    for _ in range(data.draw(st.integers(0, 3))):
        path = data.draw(st.sampled_from(list(_paths(raw))))
        if not path:
            continue
        parent = raw
        for k in path[:-1]:
            parent = parent[k]
        if data.draw(st.booleans()) and type(parent) is dict:
            parent.pop(path[-1])
        else:
            parent[path[-1]] = data.draw(ODD_VALUES)
    if type(raw.get("bodies")) is list and raw["bodies"] and type(raw["bodies"][0]) is dict and data.draw(
            st.booleans()):
        raw["bodies"][0][data.draw(st.sampled_from(["confidence", "extra"]))] = data.draw(
            st.one_of(st.none(), st.dictionaries(st.sampled_from([*messages.JOINT_NAMES, "x"]),
                                                 st.one_of(st.floats(allow_nan=True), st.integers(-1, 2)),
                                                 max_size=21)))
    fast = messages._skeleton_fast(raw)
    try:
        general = messages.RECORDS["teleop.SkeletonFrame"](raw, "")
    except messages.MessageError:
        assert fast is None
    else:
        assert fast is None or fast == general


def test_skeleton_fast_path_takes_frames_with_confidence():
    """The sensor hosts send per-joint confidence: those frames take the fast path too, with the same result."""
    from teleopd.sim.stick import STANDING

    msg = messages.skeleton_frame("kinect0", 1, 1, {1: STANDING})
    msg["bodies"][0]["confidence"] = {"head": 0.5, "hand_right": 0.0, "spine": 1.0}
    raw = msgpack.unpackb(messages.encode(msg))
    fast = messages._skeleton_fast(raw)
    assert fast is not None and fast == messages.RECORDS["teleop.SkeletonFrame"](raw, "")

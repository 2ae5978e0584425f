"""The wire contract: msgpack messages, their validation, and Zenoh encodings (see schemas/)."""

from __future__ import annotations

import math
from typing import Any, Callable

import msgpack
import numpy as np

VERSION = 1
MAX_DIM = 4096  # width/height cap, checked before any allocation
MAX_BODIES = 16
MAX_PAYLOAD = MAX_DIM * MAX_DIM * 2 + 65536
MAX_STR = 256

JOINT_NAMES = (
    "hip_center", "spine", "shoulder_center", "head",
    "shoulder_left", "elbow_left", "wrist_left", "hand_left",
    "shoulder_right", "elbow_right", "wrist_right", "hand_right",
    "hip_left", "knee_left", "ankle_left", "foot_left",
    "hip_right", "knee_right", "ankle_right", "foot_right",
)  # fmt: skip
GESTURES = ("circle", "point_left", "point_right", "stop", "turn_around", "stand")
HAND_STATES = ("open", "closed", "unknown")
ROBOT_STATES = ("no_user", "tracking", "paused", "hold")
DRIVER_STATES = ("ok", "fault", "estop", "disconnected")  # RobotState `state`: the robot host's driver
GESTURE_ACTIONS = ("pause", "resume", "toggle_mode", "none")  # what a gesture may do to its arm
MODES = ("direct", "mirror")


class MessageError(ValueError):
    """A payload that is not a valid teleop message; `kind` is its counter name, the text names the field."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def encoding(schema: str, v: int = VERSION) -> str:
    """Zenoh encoding string of a message type, e.g. application/msgpack;teleop.DepthFrame/1."""
    return f"application/msgpack;{schema}/{v}"


def encode(msg: dict[str, Any]) -> bytes:
    """Serialize a message dict (must carry "schema" and "v")."""
    return msgpack.packb(msg, use_bin_type=True)


# --- field checkers: each returns the (possibly converted) value or raises MessageError ---

Checker = Callable[[Any, str], Any]


def _fail(kind: str, path: str, why: str) -> None:
    raise MessageError(kind, f"{path}: {why}")


def _int(lo: int, hi: int) -> Checker:
    def check(x: Any, path: str) -> int:
        if type(x) is not int:
            _fail("type", path, f"expected an integer, got {type(x).__name__}")
        if not lo <= x <= hi:
            _fail("range", path, f"{x} outside [{lo}, {hi}]")
        return x

    return check


UINT = _int(0, 2**64 - 1)
INT64 = _int(-(2**63), 2**63 - 1)
DIM = _int(1, MAX_DIM)


def _str(x: Any, path: str) -> str:
    if type(x) is not str:
        _fail("type", path, f"expected a string, got {type(x).__name__}")
    if not 0 < len(x) <= MAX_STR:
        _fail("range", path, f"string length {len(x)} outside [1, {MAX_STR}]")
    return x


def _text(x: Any, path: str) -> str:
    """A string that may be empty (free text such as a driver's message)."""
    if type(x) is not str:
        _fail("type", path, f"expected a string, got {type(x).__name__}")
    if len(x) > MAX_STR:
        _fail("range", path, f"string length {len(x)} exceeds {MAX_STR}")
    return x


def _bool(x: Any, path: str) -> bool:
    if type(x) is not bool:
        _fail("type", path, f"expected true/false, got {type(x).__name__}")
    return x


def _enum(*values: str) -> Checker:
    def check(x: Any, path: str) -> str:
        if x not in values or type(x) is not str:
            _fail("enum", path, f"{x!r} is not one of {', '.join(values)}")
        return x

    return check


def _number(lo: float = -math.inf, hi: float = math.inf) -> Checker:
    def check(x: Any, path: str) -> float:
        if type(x) is not float and type(x) is not int:
            _fail("type", path, f"expected a number, got {type(x).__name__}")
        if not math.isfinite(x):
            _fail("nan", path, f"{x} is not finite")
        if not lo <= x <= hi:
            _fail("range", path, f"{x} outside [{lo}, {hi}]")
        return float(x)

    return check


FINITE = _number()
NONNEG = _number(0.0)
PROB = _number(0.0, 1.0)


def _list(item: Checker, min_len: int = 0, max_len: int = 1024) -> Checker:
    def check(x: Any, path: str) -> list:
        if type(x) is not list:
            _fail("type", path, f"expected a list, got {type(x).__name__}")
        if not min_len <= len(x) <= max_len:
            _fail("range", path, f"length {len(x)} outside [{min_len}, {max_len}]")
        return [item(v, f"{path}[{i}]") for i, v in enumerate(x)]

    return check


_VEC3 = _list(FINITE, 3, 3)
_isfinite = math.isfinite


def VEC3(x: Any, path: str) -> list[float]:  # noqa: N802 (a checker constant like the others)
    """Three finite numbers. Skeletons carry 20 per body per frame: three finite floats pass without a call per
    element; anything else takes the general check, which names what is wrong."""
    if (type(x) is list and len(x) == 3 and type(x[0]) is float and type(x[1]) is float and type(x[2]) is float
            and _isfinite(x[0]) and _isfinite(x[1]) and _isfinite(x[2])):
        return x
    return _VEC3(x, path)


def _map(item: Checker, max_len: int = 64) -> Checker:
    def check(x: Any, path: str) -> dict:
        if type(x) is not dict:
            _fail("type", path, f"expected a map, got {type(x).__name__}")
        if len(x) > max_len:
            _fail("range", path, f"{len(x)} entries, at most {max_len}")
        return {_str(k, f"{path} key"): item(v, f"{path}.{k}") for k, v in x.items()}

    return check


def _record(fields: dict[str, Checker], optional: dict[str, Checker] | None = None) -> Checker:
    optional = optional or {}

    def check(x: Any, path: str) -> dict:
        if type(x) is not dict:
            _fail("type", path or "<message>", f"expected a map, got {type(x).__name__}")
        out = {}
        for name, checker in fields.items():
            if name not in x:
                _fail("missing", _at(path, name), "required field is missing")
            out[name] = checker(x[name], _at(path, name))
        for name, checker in optional.items():
            if name in x and x[name] is not None:
                out[name] = checker(x[name], _at(path, name))
        return out

    return check


def _at(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _joints(x: Any, path: str) -> dict[str, list[float]]:
    if type(x) is not dict:
        _fail("type", path, f"expected a map, got {type(x).__name__}")
    out = {}
    for name in JOINT_NAMES:
        if name not in x:
            _fail("missing", f"{path}.{name}", "joint is missing")
        out[name] = VEC3(x[name], f"{path}.{name}")
    if len(x) != len(JOINT_NAMES):
        extra = sorted(set(map(str, x)) - set(JOINT_NAMES))
        _fail("range", f"{path}.{extra[0] if extra else '?'}", "unknown joint name")
    return out


INTRINSICS = _record({"fx": _number(1e-3), "fy": _number(1e-3), "cx": FINITE, "cy": FINITE})
SOURCE = _record({"sensor_id": _str, "seq": UINT, "stamp_ns": INT64})
def _confidence(x: Any, path: str) -> dict[str, float]:
    """Optional per-joint confidence in [0, 1]: joint names only (a subset of the 20)."""
    out = _map(PROB, len(JOINT_NAMES))(x, path)
    unknown = sorted(set(out) - set(JOINT_NAMES))
    if unknown:
        _fail("range", f"{path}.{unknown[0]}", "unknown joint name")
    return out


BODY = _record({"body_id": _int(0, 2**31 - 1), "joints": _joints}, {"confidence": _confidence})
STAMPED = {"seq": UINT, "stamp_ns": INT64}
EXECUTED = _record({"seq": UINT, "stamp_ns": INT64}, {"state": _enum(*ROBOT_STATES)})
GRIPPER_STATE = _record({"position": PROB}, {"command": _enum("open", "closed"), "width_m": NONNEG})

RECORDS: dict[str, Checker] = {
    "teleop.DepthFrame": _record(
        {"sensor_id": _str, **STAMPED, "width": DIM, "height": DIM,
         "encoding": _enum("mono16"), "data": lambda x, p: x, "intrinsics": INTRINSICS}
    ),
    "teleop.SkeletonFrame": _record({"sensor_id": _str, **STAMPED, "bodies": _list(BODY, 0, MAX_BODIES)}),
    "teleop.HandState": _record(
        {"sensor_id": _str, **STAMPED, "body_id": _int(0, 2**31 - 1), "hand": _enum("right", "left"),
         "raw": _enum(*HAND_STATES), "p_closed": PROB, "filtered": _enum(*HAND_STATES)},
        {"reason": _str, "depth_m": NONNEG, "box": _list(_int(-MAX_DIM, 2 * MAX_DIM), 4, 4),
         "p_closed_calibrated": PROB},
    ),
    "teleop.HandCrop": _record(
        {"sensor_id": _str, **STAMPED, "width": DIM, "height": DIM, "encoding": _enum("mono8"),
         "data": lambda x, p: x, "box": _list(_int(-MAX_DIM, 2 * MAX_DIM), 4, 4)}
    ),
    "teleop.GestureEvent": _record(
        {"sensor_id": _str, **STAMPED, "body_id": _int(0, 2**31 - 1), "label": _enum(*GESTURES),
         "confidence": PROB, "scores": _map(PROB, len(GESTURES))},
        {"action": _enum(*GESTURE_ACTIONS), "probabilities": _map(PROB, len(GESTURES))},
    ),
    "teleop.JointCommand": _record(
        {"robot_id": _str, **STAMPED, "source": SOURCE, "names": _list(_str, 1, 64),
         "positions": _list(FINITE, 1, 64), "velocities": _list(FINITE, 1, 64), "target": VEC3,
         "reachable": _bool, "ik_error_m": NONNEG, "mode": _enum(*MODES), "state": _enum(*ROBOT_STATES)},
        {"body_id": _int(-1, 2**31 - 1), "reason": _str},
    ),
    "teleop.GripperCommand": _record(
        {"robot_id": _str, **STAMPED, "source": SOURCE, "command": _enum("open", "closed"), "p_closed": PROB},
        {"state": _enum(*ROBOT_STATES)},
    ),
    "teleop.RobotState": _record(
        {"robot_id": _str, **STAMPED, "driver": _str, "names": _list(_str, 1, 64),
         "positions": _list(FINITE, 1, 64), "velocities": _list(FINITE, 1, 64),
         "state": _enum(*DRIVER_STATES), "message": _text},
        {"efforts": _list(FINITE, 1, 64), "gripper": GRIPPER_STATE, "source": EXECUTED},
    ),
    "teleop.Status": _record(
        {"daemon_id": _str, "stamp_ns": INT64, "uptime_s": NONNEG, "counters": _map(lambda x, p: x),
         "latency_ms": _map(lambda x, p: x), "bindings": _list(lambda x, p: x, 0, 256)},
    ),
    "teleop.GroundTruth": _record(
        {"sensor_id": _str, **STAMPED, "scenario": _str, "body_id": _int(-1, 2**31 - 1),
         "hand": _enum(*HAND_STATES), "gesture": _enum(*GESTURES), "joints": _map(VEC3, 64)},
        {"hand_pose": _str, "transition": _bool, "gesture_phase": PROB, "users": _int(0, 64), "dropout": _bool},
    ),
}


_JOINT_SET = frozenset(JOINT_NAMES)


def _skeleton_fast(raw: dict) -> dict | None:
    """A well-formed SkeletonFrame checked and copied without the general checkers' per-field calls and path
    strings (it is decoded before every JointCommand); None for anything else, which the general check then
    judges and names. Accepts exactly what that check accepts, with the same result."""
    sensor_id, seq, stamp_ns, bodies = raw.get("sensor_id"), raw.get("seq"), raw.get("stamp_ns"), raw.get("bodies")
    if not (type(sensor_id) is str and 0 < len(sensor_id) <= MAX_STR and type(seq) is int and 0 <= seq < 2**64
            and type(stamp_ns) is int and -(2**63) <= stamp_ns < 2**63 and type(bodies) is list
            and len(bodies) <= MAX_BODIES):
        return None
    out = []
    for body in bodies:
        if type(body) is not dict:
            return None
        body_id, joints, confidence = body.get("body_id"), body.get("joints"), body.get("confidence")
        if (type(body_id) is not int or not 0 <= body_id < 2**31 or type(joints) is not dict
                or len(joints) != len(JOINT_NAMES)):
            return None
        checked = {}
        for name in JOINT_NAMES:
            x = joints.get(name)
            if not (type(x) is list and len(x) == 3 and type(x[0]) is float and type(x[1]) is float
                    and type(x[2]) is float and _isfinite(x[0]) and _isfinite(x[1]) and _isfinite(x[2])):
                return None
            checked[name] = x
        checked_body = {"body_id": body_id, "joints": checked}
        if confidence is not None:  # what the sensor hosts send: joint name -> float in [0, 1]
            if type(confidence) is not dict or len(confidence) > len(JOINT_NAMES):
                return None
            for name, c in confidence.items():
                if name not in _JOINT_SET or type(c) is not float or not 0.0 <= c <= 1.0:
                    return None
            checked_body["confidence"] = dict(confidence)
        out.append(checked_body)
    return {"sensor_id": sensor_id, "seq": seq, "stamp_ns": stamp_ns, "bodies": out}


def decode(payload: bytes | bytearray | memoryview, expect: str | None = None) -> dict[str, Any]:
    """Parse and validate a payload; raise MessageError naming the bad field.

    A DepthFrame gains "depth": an (height, width) uint16 array viewing `data` (no copy).
    """
    if len(payload) > MAX_PAYLOAD:
        raise MessageError("size", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_bin_len=MAX_PAYLOAD,
                              max_str_len=65536, max_array_len=65536, max_map_len=4096)
    except Exception as e:  # msgpack raises several unrelated types for garbage
        raise MessageError("not_msgpack", f"payload is not msgpack ({type(e).__name__}: {e})") from None
    if type(raw) is not dict:
        raise MessageError("not_a_map", f"top level is {type(raw).__name__}, expected a map")
    schema = raw.get("schema")
    if type(schema) is not str or schema not in RECORDS:
        raise MessageError("schema", f"schema: unknown message type {schema!r}")
    if expect is not None and schema != expect:
        raise MessageError("schema", f"schema: got {schema}, expected {expect} on this key")
    if raw.get("v") != VERSION or type(raw.get("v")) is not int:
        raise MessageError("version", f"v: unsupported version {raw.get('v')!r} of {schema} (supported: {VERSION})")
    msg = (schema == "teleop.SkeletonFrame" and _skeleton_fast(raw)) or RECORDS[schema](raw, "")
    msg["schema"], msg["v"] = schema, VERSION
    if schema == "teleop.RobotState":
        _same_length(msg, ("positions", "velocities", "efforts"))
    if schema == "teleop.DepthFrame":
        msg["depth"] = _image(msg, 2, "<u2")
    elif schema == "teleop.HandCrop":
        msg["image"] = _image(msg, 1, "u1")
    return msg


def _same_length(msg: dict[str, Any], fields: tuple[str, ...]) -> None:
    n = len(msg["names"])
    for name in fields:
        if name in msg and len(msg[name]) != n:
            raise MessageError("range", f"{name}: {len(msg[name])} values for {n} names")


def _image(msg: dict[str, Any], bytes_per_pixel: int, dtype: str) -> np.ndarray:
    data, w, h = msg["data"], msg["width"], msg["height"]
    if type(data) is not bytes:
        raise MessageError("type", f"data: expected binary, got {type(data).__name__}")
    if len(data) != w * h * bytes_per_pixel:
        raise MessageError(
            "size", f"data: {len(data)} bytes, expected width*height*{bytes_per_pixel} = {w * h * bytes_per_pixel}"
        )
    return np.frombuffer(data, dtype=dtype).reshape(h, w)


# --- builders: the one place messages are assembled, so every producer emits the same shape ---


def depth_frame(sensor_id: str, seq: int, stamp_ns: int, depth_mm: np.ndarray, intrinsics: dict) -> dict:
    """DepthFrame from an (H, W) uint16 millimetre image."""
    depth = np.ascontiguousarray(depth_mm, dtype="<u2")
    h, w = depth.shape
    return {"schema": "teleop.DepthFrame", "v": VERSION, "sensor_id": sensor_id, "seq": int(seq),
            "stamp_ns": int(stamp_ns), "width": w, "height": h, "encoding": "mono16",
            "data": depth.tobytes(), "intrinsics": {k: float(intrinsics[k]) for k in ("fx", "fy", "cx", "cy")}}


def skeleton_frame(sensor_id: str, seq: int, stamp_ns: int, bodies: dict[int, dict[str, Any]]) -> dict:
    """SkeletonFrame from {body_id: {joint_name: xyz}}."""
    return {"schema": "teleop.SkeletonFrame", "v": VERSION, "sensor_id": sensor_id, "seq": int(seq),
            "stamp_ns": int(stamp_ns),
            "bodies": [{"body_id": int(bid), "joints": {n: [float(c) for c in joints[n]] for n in JOINT_NAMES}}
                       for bid, joints in bodies.items()]}


def make(schema: str, **fields: Any) -> dict:
    """Any other message: fields as given, with schema and version filled in."""
    return {"schema": schema, "v": VERSION, **fields}

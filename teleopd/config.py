"""Typed configuration: the one place every setting lives, loaded from TOML."""

from __future__ import annotations

import dataclasses
import logging
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .messages import GESTURE_ACTIONS


class ConfigError(ValueError):
    """A configuration value is missing, unknown or of the wrong type; the message names the key."""


@dataclass(frozen=True)
class ZenohConfig:
    """How the daemon joins the Zenoh network."""

    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast_scouting: bool = False  # off: neighbouring cells on one LAN must not cross-talk
    prefix: str = "teleop"
    # Path of a native Zenoh JSON5 config applied first (TLS, auth, ACL); the keys above override it.
    config_file: str = ""
    # Zenoh's shared-memory transport: large payloads (depth frames) between processes on one host go
    # through /dev/shm instead of the loopback socket. Both ends must have it on; off forces the socket.
    shared_memory: bool = True


@dataclass(frozen=True)
class PairingConfig:
    """How depth and skeleton frames of one sensor are paired."""

    tolerance_ms: float = 20.0  # nearest stamp_ns within this, when seq differs
    wait_depth_ms: float = 10.0  # how long a skeleton waits for its depth frame before flowing alone


@dataclass(frozen=True)
class HandConfig:
    """Hand-state stage (paper 1 §3.1, §3.3, §3.4)."""

    enabled: bool = True
    side: Literal["right", "left"] = "right"
    crop_k: float = 62.0  # L = K / d pixels, d in metres, at Kinect v1's fx = 580 px (K = 580 px × crop_half_m)
    crop_half_m: float = 0.0  # metric half-window S of L = fx·S/d with each frame's own fx; 0 = crop_k / 580 px
    threshold_mm: float = 150.0  # T of the segmentation D_min + T
    occluder_margin_mm: float = 200.0  # readings this far in front of the hand are occluders; 0 = off
    surface_step_mm: float = 100.0  # D_min only over the surface connected to the hand by steps <= this; 0 = off
    min_depth_m: float = 0.5  # hand nearer than this (or no depth reading): state "unknown"
    max_depth_m: float = 4.5  # hand further than this: "unknown" (Kinect v1 reads 0.8-4.0 m)
    representation: Literal["binarized", "segmented"] = "segmented"  # must match the model; shipped: segmented
    orient: Literal["none", "forearm"] = "none"  # rotate the crop so the forearm points up; must match the model
    model: str = ""  # path to .safetensors; "" = the shipped model
    filter: Literal["consecutive", "llr"] = "llr"
    consecutive_q: int = 15  # paper 1's Q
    llr_threshold: float = 9.0  # |cumulative log-likelihood ratio| needed to switch (docs/results/hand.md, rule 14)
    llr_clip: float = 6.0  # per-frame evidence cap (< threshold: one confident error can never switch; two can)
    publish_crop: Literal["auto", "always", "never"] = "auto"  # auto: only while someone subscribes
    # Abstain ("unknown", reason "uncertain", the gripper keeps its state) when the calibrated
    # probability of the more likely state is below this, or the crop is outside the model's
    # training range; 0.5 = only the training-range check.
    uncertain_below: float = 0.6


@dataclass(frozen=True)
class GestureConfig:
    """Dynamic-gesture stage (paper 2)."""

    enabled: bool = True
    model: str = ""  # path to .safetensors; "" = the shipped model
    sample_hz: float = 15.0  # the motion representation samples the stream at this rate, by frame stamps
    window_frames: int = 30  # sliding window (memory size t) in samples: 2 s at 15 Hz
    stride_frames: int = 1  # classify every this many samples
    threshold: float = 0.95  # minimum class probability to emit a GestureEvent
    consecutive: int = 1  # agreeing windows (at 15 Hz) needed before emitting
    refractory_s: float = 1.5  # no repeat of the same label for this long after its event (others may follow at once)
    # An event waits until the user holds still or has finished: a window holding the first half of a
    # gesture can look like another one, and the window's label is final only once the motion settles.
    settle_frames: int = 2  # newest frame differences that must all be still (0 = emit at once)
    settle_motion: float = 0.0015  # "still": mean per-pixel change of the [0, 1] body crop below this
    # gesture label -> action (messages.GESTURE_ACTIONS)
    actions: dict[str, Literal[GESTURE_ACTIONS]] = field(default_factory=lambda: {"stop": "pause", "circle": "resume"})


@dataclass(frozen=True)
class MappingConfig:
    """Invariant hand-to-robot mapping (paper 1 §3.2, eq. 1)."""

    mode: Literal["direct", "mirror"] = "mirror"
    omega_x: float = 0.35  # metres per unit of normalized hand coordinate
    omega_y: float = 0.35
    omega_z: float = 0.35
    delta_z: float = 0.30  # operating height offset, metres
    # Extra base-frame offset of P_G (0, 0 = the paper's equation). The defaults centre the mirror-mode
    # workspace of the shipped arm: u1 in [0, 1] (hand at the shoulder .. arm stretched forward) maps
    # to x in [0.15, 0.5] m in front of the base; in direct mode use offset_x of about -0.2 or less.
    offset_x: float = 0.5
    offset_y: float = -0.1
    # A sensor's per-joint confidence (SkeletonFrame bodies' optional `confidence`) below this on a joint the
    # mapping uses (torso, and the controlling side's shoulder, elbow and hand): that body does not drive the
    # arm in that frame. 0 = ignore confidence.
    min_joint_confidence: float = 0.25


@dataclass(frozen=True)
class RobotConfig:
    """Arm model."""

    urdf: str = ""  # "" = the shipped VP-6242-like arm
    ee_frame: str = "tool0"
    # Joint names to command; [] = every actuated joint on the chain to ee_frame.
    joints: list[str] = field(default_factory=list)
    neutral: list[float] = field(default_factory=list)  # comfortable posture; [] = mid-range
    # Closed loop on the robot host's RobotState (<prefix>/robot/<robot_id>/state): hold while it is missing
    # for longer than feedback_timeout_ms, reports a driver fault, or lags the command by more than
    # tracking_error_limit (rad, or m for prismatic joints) on any joint; resume from the measured joints.
    feedback: bool = False
    feedback_timeout_ms: float = 250.0
    tracking_error_limit: float = 0.35


@dataclass(frozen=True)
class IKConfig:
    """Inverse kinematics solver."""

    orientation: Literal["none", "down"] = "none"  # down: tool z axis along -Z of the base
    orientation_weight: float = 0.3  # metres per radian: how much orientation counts against position
    tolerance_m: float = 0.0005  # converged when the position error is below this...
    tolerance_rad: float = 0.005  # ...and the orientation error below this (6D goals)
    max_iterations: int = 15  # per descent (each cold-start seed has its own)
    damping: float = 1e-4  # base damping of the least-squares step, m^2
    posture_gain: float = 0.1  # redundant arms: null-space push away from the joint limits (0 = none)
    cold_restarts: int = 30  # random restarts when a cold start from the neutral posture fails
    branch_switch: bool = True  # tracking stuck (e.g. at a joint limit): move over to the nearest other solution


@dataclass(frozen=True)
class SafetyConfig:
    """Motion limits and stale-input handling."""

    velocity_scale: float = 1.0  # fraction of URDF velocity limits
    max_velocity: dict[str, float] = field(default_factory=dict)  # joint -> rad/s override
    max_acceleration: float = 10.0  # rad/s^2 for joints without an override
    acceleration: dict[str, float] = field(default_factory=dict)  # joint -> rad/s^2 override
    max_hand_jump_m: float = 0.25  # a hand jumping further in one frame is held, not followed
    smoothing_frames: float = 1.0  # goal smoothing, as its lag in frames at steady speed (0 = none)
    hold_after_ms: float = 200.0  # input stale for longer: hold
    publish_rate_hz: float = 30.0  # rate of held commands while input is stale


@dataclass(frozen=True)
class PlausibilityConfig:
    """Physical bounds of sensor messages; one outside them is rejected before any stage (teleopd.plausibility)."""

    enabled: bool = True
    min_depth_m: float = 0.1  # every joint's z (camera frame) at least this...
    max_depth_m: float = 12.0  # ...and at most this
    max_lateral_m: float = 8.0  # |x| and |y| of every joint at most this
    bone_margin_m: float = 0.15  # tracker noise allowed on top of each bone's longest human length
    min_bone_m: float = 1e-4  # a bone shorter than this: coincident joints (tracker noise alone gives > 3 mm)
    min_torso_m: float = 0.15  # hip_center to shoulder_center at least this (a small child's is ~0.3 m)
    min_fov_deg: float = 20.0  # the field of view fx and fy give over the image's width and height...
    max_fov_deg: float = 150.0  # ...within this band on each axis


@dataclass(frozen=True)
class GuardConfig:
    """What the runtime does when a stage raises: drop the frame, mark the binding degraded, restart it."""

    degraded_failures: int = 5  # this many failed frames within degraded_window_s: the binding is `degraded`
    degraded_window_s: float = 10.0
    restart_after_failures: int = 30  # consecutive failed frames: restart the binding with fresh stage state


@dataclass(frozen=True)
class Ros2Config:
    """ROS 2 topics beside the teleop keys: rmw_zenoh's wire format, or zenoh-bridge-ros2dds' plain keys."""

    enabled: bool = False
    domain_id: int = 0  # ROS_DOMAIN_ID of the ROS 2 side (0..232)
    namespace: str = "teleop"  # topics are /<namespace>/<robot_id|sensor_id>/...
    # rmw_zenoh: keys <domain>/<topic>/<type>/<hash>, attachment, liveliness tokens (ROS 2 nodes with
    # RMW_IMPLEMENTATION=rmw_zenoh_cpp see the topics); bridge: keys <topic>, CDR only (zenoh-bridge-ros2dds).
    mode: Literal["rmw_zenoh", "bridge"] = "rmw_zenoh"
    node_name: str = "teleopd"  # the ROS 2 node the topics belong to (rmw_zenoh mode)


@dataclass(frozen=True)
class BindingConfig:
    """One sensor driving one robot, with its own pipeline."""

    sensor_id: str = "kinect0"
    robot_id: str = "arm0"
    hand: HandConfig = field(default_factory=HandConfig)
    gesture: GestureConfig = field(default_factory=GestureConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)


@dataclass(frozen=True)
class Config:
    """Whole daemon configuration."""

    daemon_id: str = "teleopd0"
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    status_period_s: float = 1.0
    # The recognition stages (hand, gripper, gesture) of every binding run in one worker thread, so the
    # command path (user, arm) never waits for a CNN and the ONNX runtime, which releases the GIL, uses a second core.
    recognition_thread: bool = True
    # The hand and gesture stages of every binding run in a child process (teleopd.recognition) instead: the
    # daemon's interpreter keeps the command path and the child's Python uses the second core. Takes precedence
    # over recognition_thread; a child that dies is counted and started again.
    recognition_process: bool = True
    # Frames of one binding that may wait for the worker; beyond, the oldest waiting one is skipped
    # (Status recognition_overwritten). 3 frames = 100 ms of lag at 30 fps before any is lost.
    recognition_queue_frames: int = 3
    # READY once the command path (user, arm) is built; the hand and gesture models load after it in a thread
    # (HandState reason "loading", no gesture events until then). Their weights' headers are checked first.
    lazy_recognition: bool = True
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    pairing: PairingConfig = field(default_factory=PairingConfig)
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    ros2: Ros2Config = field(default_factory=Ros2Config)
    bindings: list[BindingConfig] = field(default_factory=lambda: [BindingConfig()])


def _build(cls: type, data: Any, path: str) -> Any:
    """Build dataclass `cls` from a TOML table, checking every key and type."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or '<root>'}: expected a table, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{_join(path, unknown[0])}: unknown key (known: {', '.join(sorted(fields))})")
    kwargs = {name: _coerce(hints[name], value, _join(path, name)) for name, value in data.items()}
    return cls(**kwargs)


def _coerce(hint: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, path)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{path}: {value!r} is not one of {', '.join(map(repr, args))}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__}")
        return [_coerce(args[0], v, f"{path}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        return {str(k): _coerce(args[1], v, _join(path, k)) for k, v in value.items()}
    if origin in (typing.Union, types.UnionType):
        raise ConfigError(f"{path}: union types are not supported in config")  # pragma: no cover
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {type(value).__name__}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(f"{path}: must be finite")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {type(value).__name__}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {type(value).__name__}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {type(value).__name__}")
        return value
    raise ConfigError(f"{path}: unsupported type {hint}")  # pragma: no cover


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def _check(config: Config) -> Config:
    """Cross-field checks that types alone cannot express."""
    if not config.bindings:
        raise ConfigError("bindings: at least one sensor→robot binding is required")
    seen_sensors: set[str] = set()
    seen_robots: set[str] = set()
    for i, b in enumerate(config.bindings):
        where = f"bindings[{i}]"
        for name, value in (("sensor_id", b.sensor_id), ("robot_id", b.robot_id)):
            if not value or any(c in value for c in "/*$?# "):
                raise ConfigError(f"{where}.{name}: {value!r} must be a non-empty key chunk (no / * $ ? # or spaces)")
        if b.sensor_id in seen_sensors:
            raise ConfigError(f"{where}.sensor_id: {b.sensor_id!r} is bound twice")
        if b.robot_id in seen_robots:
            raise ConfigError(f"{where}.robot_id: {b.robot_id!r} is bound twice")
        seen_sensors.add(b.sensor_id)
        seen_robots.add(b.robot_id)
        positive = {
            "hand.crop_k": b.hand.crop_k,
            "hand.threshold_mm": b.hand.threshold_mm,
            "hand.consecutive_q": b.hand.consecutive_q,
            "hand.llr_threshold": b.hand.llr_threshold,
            "gesture.sample_hz": b.gesture.sample_hz,
            "gesture.window_frames": b.gesture.window_frames,
            "gesture.stride_frames": b.gesture.stride_frames,
            "safety.velocity_scale": b.safety.velocity_scale,
            "safety.max_acceleration": b.safety.max_acceleration,
            "safety.max_hand_jump_m": b.safety.max_hand_jump_m,
            "safety.hold_after_ms": b.safety.hold_after_ms,
            "safety.publish_rate_hz": b.safety.publish_rate_hz,
            "ik.max_iterations": b.ik.max_iterations,
            "robot.feedback_timeout_ms": b.robot.feedback_timeout_ms,
            "robot.tracking_error_limit": b.robot.tracking_error_limit,
        }
        for key, value in positive.items():
            if value <= 0:
                raise ConfigError(f"{where}.{key}: must be > 0, got {value}")
        for key in ("occluder_margin_mm", "surface_step_mm", "crop_half_m"):
            if getattr(b.hand, key) < 0:
                raise ConfigError(f"{where}.hand.{key}: must be >= 0 (0 = off), got {getattr(b.hand, key)}")
        if not 0.0 <= b.mapping.min_joint_confidence <= 1.0:
            raise ConfigError(f"{where}.mapping.min_joint_confidence: must be in [0, 1], got "
                              f"{b.mapping.min_joint_confidence}")
        if not 0.0 <= b.hand.uncertain_below < 1.0:
            raise ConfigError(f"{where}.hand.uncertain_below: must be in [0, 1), got {b.hand.uncertain_below}")
        if not 0.0 < b.gesture.threshold <= 1.0:
            raise ConfigError(f"{where}.gesture.threshold: must be in (0, 1], got {b.gesture.threshold}")
    pl = config.plausibility
    if not 0 <= pl.min_depth_m < pl.max_depth_m or not 0 < pl.min_fov_deg < pl.max_fov_deg < 180:
        raise ConfigError("plausibility: needs 0 <= min_depth_m < max_depth_m and 0 < min_fov_deg < max_fov_deg < 180")
    for key in ("max_lateral_m", "bone_margin_m", "min_bone_m", "min_torso_m"):
        if getattr(pl, key) < 0:
            raise ConfigError(f"plausibility.{key}: must be >= 0, got {getattr(pl, key)}")
    for key in ("degraded_failures", "degraded_window_s", "restart_after_failures"):
        if getattr(config.guard, key) <= 0:
            raise ConfigError(f"guard.{key}: must be > 0, got {getattr(config.guard, key)}")
    if config.recognition_queue_frames < 1:
        raise ConfigError(f"recognition_queue_frames: must be >= 1, got {config.recognition_queue_frames}")
    if config.status_period_s <= 0:
        raise ConfigError(f"status_period_s: must be > 0, got {config.status_period_s}")
    if not config.zenoh.prefix or "*" in config.zenoh.prefix:
        raise ConfigError(f"zenoh.prefix: {config.zenoh.prefix!r} must be a non-empty key expression without wildcards")
    _check_ros2(config)
    return config


def _ros_token(name: str) -> bool:
    # ROS 2 name rules (design.ros2.org "Topic and Service names"): [A-Za-z0-9_], not starting with a digit.
    return bool(name) and name.isascii() and name.replace("_", "a").isalnum() and not name[0].isdigit()


def _check_ros2(config: Config) -> None:
    ros2 = config.ros2
    if not 0 <= ros2.domain_id <= 232:
        raise ConfigError(f"ros2.domain_id: must be in 0..232 (ROS_DOMAIN_ID), got {ros2.domain_id}")
    ns = ros2.namespace.strip("/")
    if ns and not all(_ros_token(t) for t in ns.split("/")):
        raise ConfigError(f"ros2.namespace: {ros2.namespace!r} must be ROS name tokens ([A-Za-z0-9_], "
                          "not starting with a digit) separated by '/'")
    if not _ros_token(ros2.node_name):
        raise ConfigError(f"ros2.node_name: {ros2.node_name!r} must be [A-Za-z0-9_], not starting with a digit")
    if ros2.enabled:
        for i, b in enumerate(config.bindings):
            for name, value in (("sensor_id", b.sensor_id), ("robot_id", b.robot_id)):
                if not _ros_token(value):
                    raise ConfigError(f"bindings[{i}].{name}: {value!r} is not a ROS name token ([A-Za-z0-9_], "
                                      "not starting with a digit), needed in ROS 2 topic names while ros2.enabled")
                # Bridge keys are the bare topic names: under the teleop prefix they would mix CDR into teleop/**.
                key = "/".join(p for p in (ns, value) if p)
                if ros2.mode == "bridge" and (key + "/").startswith(config.zenoh.prefix + "/"):
                    raise ConfigError(f"ros2.namespace: {ros2.namespace!r} puts bridge-mode topic keys ({key}/...) "
                                      f"under zenoh.prefix {config.zenoh.prefix!r}; choose another namespace")


def from_dict(data: dict[str, Any]) -> Config:
    """Build and check a Config from a plain dict (a parsed TOML document)."""
    return _check(_build(Config, _renamed_keys(data), ""))


def _renamed_keys(data: dict[str, Any]) -> dict[str, Any]:
    """Older keys still read, with a warning: `gesture.bindings` is now `gesture.actions`, and
    `gesture.frame_step` (every N-th frame of a 30 fps sensor) is now `gesture.sample_hz` = 30 / N."""
    warn = logging.getLogger("teleopd.config").warning
    for i, binding in enumerate(data.get("bindings", []) if isinstance(data.get("bindings"), list) else []):
        gesture = binding.get("gesture") if isinstance(binding, dict) else None
        if not isinstance(gesture, dict):
            continue
        if "bindings" in gesture and "actions" not in gesture:
            warn("bindings[%d].gesture.bindings is now called gesture.actions; please rename it", i)
            gesture["actions"] = gesture.pop("bindings")
        step = gesture.get("frame_step")
        if "sample_hz" not in gesture and isinstance(step, int) and not isinstance(step, bool) and step > 0:
            warn("bindings[%d].gesture.frame_step is replaced by gesture.sample_hz (frames are sampled by time); "
                 "read as sample_hz = %g", i, 30.0 / step)
            gesture["sample_hz"] = 30.0 / gesture.pop("frame_step")
    return data


def load(path: str | Path) -> Config:
    """Load and check a TOML config file."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror})") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from e
    return from_dict(data)


def to_dict(config: Any) -> Any:
    """The effective config as plain data (served on the config queryable)."""
    return dataclasses.asdict(config)

"""teleop messages as Foxglove messages: well-known schemas (images, scenes, transforms, joints) and JSON.

`Converter.convert` maps one decoded teleop message to [(topic, message)], where a message is a
`foxglove.messages` object (protobuf, a well-known schema) or a dict (JSON, with the teleop JSON Schema).
The same output feeds the live WebSocket server and the MCAP recorder.
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    FrameTransform,
    FrameTransforms,
    JointState,
    JointStates,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    RawImage,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from scipy.spatial.transform import Rotation

from .robot import RobotModel

__all__ = ["BONES", "CameraPose", "Converter", "FoxgloveOut", "json_schema", "serialized"]

FoxgloveOut = Union[object, dict]

# Kinect v1 skeleton bones, parent -> child.
BONES = (
    ("hip_center", "spine"), ("spine", "shoulder_center"), ("shoulder_center", "head"),
    ("shoulder_center", "shoulder_left"), ("shoulder_left", "elbow_left"), ("elbow_left", "wrist_left"),
    ("wrist_left", "hand_left"), ("shoulder_center", "shoulder_right"), ("shoulder_right", "elbow_right"),
    ("elbow_right", "wrist_right"), ("wrist_right", "hand_right"), ("hip_center", "hip_left"),
    ("hip_left", "knee_left"), ("knee_left", "ankle_left"), ("ankle_left", "foot_left"),
    ("hip_center", "hip_right"), ("hip_right", "knee_right"), ("knee_right", "ankle_right"),
    ("ankle_right", "foot_right"),
)  # fmt: skip
# The camera's optical frame (x right, y down, z forward) in its body frame (x forward, z up): REP-103.
OPTICAL = Rotation.from_euler("xyz", [-90.0, 0.0, -90.0], degrees=True)
SCHEMA_DIRS = (Path(__file__).resolve().parents[1] / "schemas",)
HAND_COLOURS = {"open": (0.2, 0.8, 0.3, 1.0), "closed": (0.9, 0.3, 0.2, 1.0), "unknown": (0.6, 0.6, 0.6, 1.0)}
MEASURED_FRESH_NS = 500_000_000  # measured state this recent drives the arm's transforms instead of commands


def json_schema(name: str) -> dict:
    """The teleop JSON Schema of message type `name` (e.g. "teleop.HandState"); {} when there is none."""
    for folder in SCHEMA_DIRS:
        path = folder / f"{name.removeprefix('teleop.')}.schema.json"
        if path.is_file():
            return json.loads(path.read_text())
    return {}


@dataclass(frozen=True)
class CameraPose:
    """Where the depth camera sits in the world (the robot base is the world's origin): metres, yaw in degrees."""

    x: float = 3.5
    y: float = 0.0
    z: float = 0.8
    yaw_deg: float = 180.0  # 180: facing the robot, the user between the two as in mirror mode

    @classmethod
    def parse(cls, text: str) -> "CameraPose":
        """From "x,y,z,yaw_deg"; raises ValueError naming the problem."""
        parts = text.split(",")
        if len(parts) != 4:
            raise ValueError(f"camera pose {text!r}: expected x,y,z,yaw_deg")
        values = [float(p) for p in parts]
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"camera pose {text!r}: values must be finite")
        return cls(*values)


def _stamp(stamp_ns: int) -> Timestamp:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def _p(v) -> Point3:
    return Point3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _v(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _colour(rgba) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _quat(rotation: Rotation) -> Quaternion:
    x, y, z, w = rotation.as_quat()
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def optical_frame(sensor_id: str) -> str:
    return f"{sensor_id}/optical"


def camera_transforms(sensor_id: str, pose: CameraPose, stamp_ns: int) -> FrameTransforms:
    """world -> <sensor> (its body, at `pose`) -> <sensor>/optical (the frame of depth and skeletons)."""
    stamp = _stamp(stamp_ns)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=sensor_id,
                       translation=Vector3(x=pose.x, y=pose.y, z=pose.z),
                       rotation=_quat(Rotation.from_euler("z", pose.yaw_deg, degrees=True))),
        FrameTransform(timestamp=stamp, parent_frame_id=sensor_id, child_frame_id=optical_frame(sensor_id),
                       translation=Vector3(x=0, y=0, z=0), rotation=_quat(OPTICAL)),
    ])


def depth_image(msg: dict) -> RawImage:
    """A DepthFrame as a 16UC1 image in millimetres (0 = no reading)."""
    return RawImage(timestamp=_stamp(msg["stamp_ns"]), frame_id=optical_frame(msg["sensor_id"]), width=msg["width"],
                    height=msg["height"], encoding="16UC1", step=msg["width"] * 2,
                    data=np.ascontiguousarray(msg["depth"], dtype="<u2").tobytes())


def camera_info(msg: dict) -> CameraCalibration:
    """The DepthFrame's pinhole intrinsics (no distortion), so the 3D panel can project the image."""
    k = msg["intrinsics"]
    fx, fy, cx, cy = k["fx"], k["fy"], k["cx"], k["cy"]
    return CameraCalibration(timestamp=_stamp(msg["stamp_ns"]), frame_id=optical_frame(msg["sensor_id"]),
                             width=msg["width"], height=msg["height"], distortion_model="plumb_bob",
                             D=[0.0] * 5, K=[fx, 0, cx, 0, fy, cy, 0, 0, 1], R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
                             P=[fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0])


def skeleton_scene(msg: dict) -> SceneUpdate:
    """Every tracked body: a sphere per joint and its bones, in the camera's optical frame (older bodies cleared)."""
    stamp = _stamp(msg["stamp_ns"])
    entities = []
    for body in msg["bodies"]:
        joints = body["joints"]
        lines = [LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.02, color=_colour((0.2, 0.6, 1, 1)),
                               points=[_p(joints[a]) if k == 0 else _p(joints[b]) for a, b in BONES for k in (0, 1)])]
        spheres = [SpherePrimitive(pose=Pose(position=_v(xyz), orientation=Quaternion(w=1.0)),
                                   size=Vector3(x=0.05, y=0.05, z=0.05), color=_colour((1, 0.8, 0.2, 1)))
                   for xyz in joints.values()]
        entities.append(SceneEntity(timestamp=stamp, frame_id=optical_frame(msg["sensor_id"]),
                                    id=f"body/{body['body_id']}", lines=lines, spheres=spheres))
    return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)],
                       entities=entities)


def hand_box_scene(msg: dict, intrinsics: dict) -> SceneUpdate:
    """The hand crop box, back-projected at the hand's depth, coloured and labelled by the filtered hand state."""
    stamp = _stamp(msg["stamp_ns"])
    deletion = SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)
    box, d = msg.get("box"), msg.get("depth_m")
    if not box or not d:
        return SceneUpdate(deletions=[deletion])
    fx, fy, cx, cy = intrinsics["fx"], intrinsics["fy"], intrinsics["cx"], intrinsics["cy"]
    u0, v0, u1, v1 = box
    corners = [((u - cx) * d / fx, (v - cy) * d / fy, d) for u, v in ((u0, v0), (u1, v0), (u1, v1), (u0, v1), (u0, v0))]
    rgba = HAND_COLOURS.get(msg["filtered"], HAND_COLOURS["unknown"])
    x, y, z = corners[0]
    return SceneUpdate(deletions=[deletion], entities=[SceneEntity(
        timestamp=stamp, frame_id=optical_frame(msg["sensor_id"]), id=f"hand/{msg['hand']}",
        lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.01, color=_colour(rgba),
                             points=[_p(c) for c in corners])],
        texts=[TextPrimitive(pose=Pose(position=Vector3(x=x, y=y - 0.03, z=z), orientation=Quaternion(w=1.0)),
                             billboard=True, font_size=14, scale_invariant=True, color=_colour(rgba),
                             text=f"{msg['hand']} {msg['filtered']} ({msg['p_closed']:.2f})")])])


def joint_states(msg: dict, efforts: list[float] | None = None) -> JointStates:
    """JointCommand or RobotState positions and velocities as foxglove.JointStates."""
    velocities = msg.get("velocities") or [0.0] * len(msg["names"])
    efforts = efforts or [0.0] * len(msg["names"])
    return JointStates(timestamp=_stamp(msg["stamp_ns"]), joints=[
        JointState(name=n, position=float(p), velocity=float(v), effort=float(e))
        for n, p, v, e in zip(msg["names"], msg["positions"], velocities, efforts)])


def _jsonable(msg: dict) -> dict:
    return {k: v for k, v in msg.items() if not isinstance(v, (bytes, np.ndarray))}


class Converter:
    """Stateful conversion: remembers each sensor's intrinsics, each robot's URDF model and measured-state age."""

    def __init__(self, camera: CameraPose = CameraPose()):
        self.camera = camera
        self._lock = threading.Lock()  # convert() runs in Zenoh's threads
        self.intrinsics: dict[str, dict] = {}
        self.models: dict[str, RobotModel] = {}
        self._measured_ns: dict[str, int] = {}
        self.sensors: set[str] = set()

    def set_urdf(self, robot_id: str, urdf_text: str, stamp_ns: int) -> list[tuple[str, FoxgloveOut]]:
        """Take a robot's URDF (raises ValueError if it does not parse); returns its model scene."""
        model = RobotModel(robot_id, urdf_text)
        with self._lock:
            self.models[robot_id] = model
        return [(f"/{robot_id}/model", model.scene(stamp_ns)),
                (f"/{robot_id}/robot_description", {"data": urdf_text})]

    def robot_ids(self) -> set[str]:
        with self._lock:
            return set(self.models)

    def forget_models(self) -> None:
        with self._lock:
            self.models.clear()

    def static(self, stamp_ns: int) -> list[tuple[str, FoxgloveOut]]:
        """What a late joiner needs again: camera placement and robot models."""
        with self._lock:
            sensors, models = sorted(self.sensors), list(self.models.values())
        out: list[tuple[str, FoxgloveOut]] = [("/tf", camera_transforms(s, self.camera, stamp_ns)) for s in sensors]
        out += [(f"/{m.robot_id}/model", m.scene(stamp_ns)) for m in models]
        return out

    def convert(self, schema: str, msg: dict, recv_ns: int) -> list[tuple[str, FoxgloveOut]]:
        """The Foxglove messages of one decoded teleop message ([] for types not shown)."""
        if schema == "teleop.DepthFrame":
            sensor = msg["sensor_id"]
            with self._lock:
                self.intrinsics[sensor] = msg["intrinsics"]
                new = sensor not in self.sensors
                self.sensors.add(sensor)
            out = [(f"/{sensor}/depth", depth_image(msg)), (f"/{sensor}/camera_info", camera_info(msg))]
            return out + ([("/tf", camera_transforms(sensor, self.camera, msg["stamp_ns"]))] if new else [])
        if schema == "teleop.SkeletonFrame":
            with self._lock:
                new = msg["sensor_id"] not in self.sensors
                self.sensors.add(msg["sensor_id"])
            out = [(f"/{msg['sensor_id']}/skeleton", skeleton_scene(msg))]
            return out + ([("/tf", camera_transforms(msg["sensor_id"], self.camera, msg["stamp_ns"]))] if new else [])
        if schema == "teleop.HandState":
            out = [(f"/{msg['sensor_id']}/hand", _jsonable(msg))]
            with self._lock:
                intrinsics = self.intrinsics.get(msg["sensor_id"])
            if intrinsics is not None:
                out.append((f"/{msg['sensor_id']}/hand_box", hand_box_scene(msg, intrinsics)))
            return out
        if schema == "teleop.GestureEvent":
            return [(f"/{msg['sensor_id']}/gesture", _jsonable(msg))]
        if schema == "teleop.JointCommand":
            robot = msg["robot_id"]
            out = [(f"/{robot}/joint_command", _jsonable(msg)), (f"/{robot}/joint_states", joint_states(msg))]
            with self._lock:
                model = self.models.get(robot)
                measured_fresh = recv_ns - self._measured_ns.get(robot, -MEASURED_FRESH_NS) < MEASURED_FRESH_NS
            if model is not None and not measured_fresh:
                out.append(("/tf", model.transforms(msg["names"], msg["positions"], msg["stamp_ns"])))
            return out
        if schema == "teleop.RobotState":
            robot = msg["robot_id"]
            out = [(f"/{robot}/state", _jsonable(msg)),
                   (f"/{robot}/measured_joint_states", joint_states(msg, msg.get("efforts")))]
            with self._lock:
                self._measured_ns[robot] = recv_ns
                model = self.models.get(robot)
            if model is not None:
                out.append(("/tf", model.transforms(msg["names"], msg["positions"], msg["stamp_ns"])))
            return out
        if schema == "teleop.GripperCommand":
            return [(f"/{msg['robot_id']}/gripper", _jsonable(msg))]
        if schema == "teleop.Status":
            return [(f"/{msg['daemon_id']}/status", _jsonable(msg))]
        return []



DESCRIPTION_SCHEMA = {"title": "std_msgs/msg/String", "type": "object", "properties": {"data": {"type": "string"}}}


def serialized(payload: FoxgloveOut) -> tuple[str, str, bytes, str, bytes]:
    """(schema name, schema encoding, schema data, message encoding, message bytes) of one converted message."""
    if isinstance(payload, dict):
        name = payload.get("schema", "")
        schema = json_schema(name) if name else DESCRIPTION_SCHEMA
        data = json.dumps(payload).encode()
        return schema.get("title", name), "jsonschema", json.dumps(schema).encode(), "json", data
    schema = type(payload).get_schema()
    return schema.name, schema.encoding, bytes(schema.data), "protobuf", bytes(payload.encode())

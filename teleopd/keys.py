"""Key expressions of the wire contract (schemas/README.md), under a configurable prefix."""

from __future__ import annotations


def depth(prefix: str, sensor_id: str) -> str:
    return f"{prefix}/sensor/{sensor_id}/depth"


def skeleton(prefix: str, sensor_id: str) -> str:
    return f"{prefix}/sensor/{sensor_id}/skeleton"


def truth(prefix: str, sensor_id: str) -> str:
    return f"{prefix}/sensor/{sensor_id}/truth"


def hand(prefix: str, sensor_id: str) -> str:
    return f"{prefix}/sensor/{sensor_id}/hand"


def hand_crop(prefix: str, sensor_id: str) -> str:
    return f"{prefix}/sensor/{sensor_id}/hand_crop"


def gesture(prefix: str, sensor_id: str) -> str:
    return f"{prefix}/sensor/{sensor_id}/gesture"


def joints(prefix: str, robot_id: str) -> str:
    return f"{prefix}/robot/{robot_id}/joints"


def gripper(prefix: str, robot_id: str) -> str:
    return f"{prefix}/robot/{robot_id}/gripper"


def robot_state(prefix: str, robot_id: str) -> str:
    return f"{prefix}/robot/{robot_id}/state"


def urdf(prefix: str, robot_id: str) -> str:
    return f"{prefix}/robot/{robot_id}/urdf"


def status(prefix: str, daemon_id: str) -> str:
    return f"{prefix}/daemon/{daemon_id}/status"


def config(prefix: str, daemon_id: str) -> str:
    return f"{prefix}/daemon/{daemon_id}/config"


def liveliness(prefix: str, daemon_id: str) -> str:
    return f"{prefix}/daemon/{daemon_id}"

"""The kinematic tree of a URDF as plain data, for the browser to draw and run forward kinematics on."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any


def _floats(text: str | None, default: list[float]) -> list[float]:
    return [float(v) for v in text.split()] if text else list(default)


def parse_urdf(text: str) -> dict[str, Any]:
    """{name, root, joints: [{name, type, parent, child, xyz, rpy, axis, lower, upper, mimic}]} in tree order.

    Joints are listed parents first, so a single pass computes every link's pose. Raises ValueError.
    """
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as e:
        raise ValueError(f"URDF does not parse: {e}") from None
    if robot.tag != "robot":
        raise ValueError(f"URDF root element is <{robot.tag}>, expected <robot>")
    links = [link.get("name") for link in robot.findall("link")]
    joints = []
    for j in robot.findall("joint"):
        origin = j.find("origin")
        axis = j.find("axis")
        limit = j.find("limit")
        mimic = j.find("mimic")
        joints.append({
            "name": j.get("name"), "type": j.get("type", "fixed"),
            "parent": j.find("parent").get("link"), "child": j.find("child").get("link"),
            "xyz": _floats(origin.get("xyz") if origin is not None else None, [0, 0, 0]),
            "rpy": _floats(origin.get("rpy") if origin is not None else None, [0, 0, 0]),
            "axis": _floats(axis.get("xyz") if axis is not None else None, [1, 0, 0]),
            "lower": float(limit.get("lower", 0)) if limit is not None else None,
            "upper": float(limit.get("upper", 0)) if limit is not None else None,
            "mimic": None if mimic is None else {"joint": mimic.get("joint"),
                                                 "multiplier": float(mimic.get("multiplier", 1)),
                                                 "offset": float(mimic.get("offset", 0))},
        })
    children = {j["child"] for j in joints}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise ValueError(f"URDF must have exactly one root link, found {roots}")
    ordered, frontier = [], [roots[0]]
    by_parent: dict[str, list[dict]] = {}
    for j in joints:
        by_parent.setdefault(j["parent"], []).append(j)
    while frontier:
        link = frontier.pop(0)
        for j in by_parent.get(link, []):
            ordered.append(j)
            frontier.append(j["child"])
    return {"name": robot.get("name", ""), "root": roots[0], "links": links, "joints": ordered}

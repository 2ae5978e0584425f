"""A URDF arm for Foxglove: its link visuals as a SceneUpdate and its joint positions as FrameTransforms."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from scipy.spatial.transform import Rotation

from ..dashboard.urdf import parse_urdf

__all__ = ["RobotModel"]

GREY = (0.75, 0.75, 0.78, 1.0)


def _floats(text: str | None, default: tuple[float, ...]) -> list[float]:
    return [float(v) for v in text.split()] if text else list(default)


def _quat(rotation: Rotation) -> Quaternion:
    x, y, z, w = rotation.as_quat()
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def _vec(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _stamp(stamp_ns: int) -> Timestamp:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: Rotation
    offset: np.ndarray
    axis: np.ndarray
    mimic: dict | None


class RobotModel:
    """One robot's kinematic tree; frames are named `<robot_id>/<link>` so several robots share one scene."""

    def __init__(self, robot_id: str, urdf_text: str):
        tree = parse_urdf(urdf_text)  # raises ValueError on a bad URDF
        self.robot_id = robot_id
        self.root = tree["root"]
        self.joints = [
            _Joint(j["name"], j["type"], j["parent"], j["child"], Rotation.from_euler("xyz", j["rpy"]),
                   np.asarray(j["xyz"], float), np.asarray(j["axis"], float) / (np.linalg.norm(j["axis"]) or 1.0),
                   j["mimic"])
            for j in tree["joints"]
        ]
        self._visuals = self._parse_visuals(urdf_text)

    def frame(self, link: str) -> str:
        return f"{self.robot_id}/{link}"

    @staticmethod
    def _parse_visuals(text: str) -> dict[str, list[tuple[str, list[float], list[float], list[float], tuple]]]:
        """link -> [(shape, xyz, rpy, dimensions, rgba)] for boxes, cylinders and spheres (meshes are skipped)."""
        robot = ET.fromstring(text)
        colours = {m.get("name"): tuple(_floats(c.get("rgba"), GREY))
                   for m in robot.findall("material") if (c := m.find("color")) is not None}
        out: dict[str, list] = {}
        for link in robot.findall("link"):
            for visual in link.findall("visual"):
                origin = visual.find("origin")
                xyz = _floats(origin.get("xyz") if origin is not None else None, (0, 0, 0))
                rpy = _floats(origin.get("rpy") if origin is not None else None, (0, 0, 0))
                material = visual.find("material")
                rgba = GREY
                if material is not None:
                    colour = material.find("color")
                    rgba = tuple(_floats(colour.get("rgba"), GREY)) if colour is not None else colours.get(
                        material.get("name"), GREY)
                geometry = visual.find("geometry")
                for shape in (geometry if geometry is not None else []):
                    if shape.tag == "box":
                        dims = _floats(shape.get("size"), (0.1, 0.1, 0.1))
                    elif shape.tag == "cylinder":
                        r, length = float(shape.get("radius", 0.05)), float(shape.get("length", 0.1))
                        dims = [2 * r, 2 * r, length]
                    elif shape.tag == "sphere":
                        dims = [2 * float(shape.get("radius", 0.05))] * 3
                    else:
                        continue
                    out.setdefault(link.get("name"), []).append((shape.tag, xyz, rpy, dims, rgba))
        return out

    def scene(self, stamp_ns: int) -> SceneUpdate:
        """The link visuals, each entity locked to its link's frame (it moves with the transforms)."""
        entities = []
        for link, visuals in self._visuals.items():
            cubes, cylinders, spheres = [], [], []
            for shape, xyz, rpy, dims, rgba in visuals:
                pose = Pose(position=_vec(xyz), orientation=_quat(Rotation.from_euler("xyz", rpy)))
                color = Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
                size = _vec(dims)
                if shape == "box":
                    cubes.append(CubePrimitive(pose=pose, size=size, color=color))
                elif shape == "cylinder":  # Foxglove's cylinder runs along its z axis, as URDF's does
                    cylinders.append(CylinderPrimitive(pose=pose, size=size, bottom_scale=1.0, top_scale=1.0,
                                                       color=color))
                else:
                    spheres.append(SpherePrimitive(pose=pose, size=size, color=color))
            entities.append(SceneEntity(timestamp=_stamp(stamp_ns), frame_id=self.frame(link),
                                        id=f"{self.robot_id}/{link}", frame_locked=True, cubes=cubes,
                                        cylinders=cylinders, spheres=spheres))
        return SceneUpdate(entities=entities)

    def local_transforms(self, names: list[str], positions: list[float]) -> list[tuple[str, str, np.ndarray, Rotation]]:
        """(parent link, child link, translation, rotation) of every joint at these positions.

        Joints not named are at 0; a mimic joint follows its master.
        """
        q = dict(zip(names, positions))
        out = []
        for j in self.joints:
            value = q.get(j.name, 0.0)
            if j.mimic is not None:
                value = j.mimic["multiplier"] * q.get(j.mimic["joint"], 0.0) + j.mimic["offset"]
            rotation, translation = j.origin, j.offset
            if j.type in ("revolute", "continuous"):
                rotation = j.origin * Rotation.from_rotvec(j.axis * value)
            elif j.type == "prismatic":
                translation = j.offset + j.origin.apply(j.axis * value)
            out.append((j.parent, j.child, translation, rotation))
        return out

    def transforms(self, names: list[str], positions: list[float], stamp_ns: int) -> FrameTransforms:
        """world -> root link, then parent -> child of every joint, as foxglove.FrameTransforms."""
        stamp = _stamp(stamp_ns)
        out = [FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=self.frame(self.root),
                              translation=_vec((0, 0, 0)), rotation=_quat(Rotation.identity()))]
        out += [FrameTransform(timestamp=stamp, parent_frame_id=self.frame(parent), child_frame_id=self.frame(child),
                               translation=_vec(t), rotation=_quat(r))
                for parent, child, t, r in self.local_transforms(names, positions)]
        return FrameTransforms(transforms=out)

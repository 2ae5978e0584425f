"""A scene (people, floor, walls, clutter, camera mounting) and rendering it into one sensor frame."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .body import Pose, Subject, person_in_ground
from .noise import apply_noise
from .raycast import CLUTTER, FLOOR, PERSON_BASE, RIGHT_HAND, LEFT_HAND, WALL, Primitives, render
from .sensor import Sensor
from .skeleton import SkeletonModel


@dataclass(frozen=True)
class Person:
    """Who stands where, how."""

    subject: Subject
    pose: Pose


@dataclass
class Scene:
    """Everything in view. Positions are in the floor frame F: the ground frame G (x right, y down,
    z forward, level) with its origin on the floor below the camera, so heights are -y."""

    people: list[Person] = field(default_factory=list)
    camera_height: float = 1.0  # m above the floor
    camera_pitch: float = 0.0  # rad, positive = tilted down
    floor: bool = True
    back_wall_z: float | None = 4.5  # m from the camera; beyond max range it reads 0
    side_wall_x: float | None = None  # signed x of a side wall (m)
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)  # centre, R, half (F)
    # Near-infrared reflectance per label code (time-of-flight sensors only); missing: default_albedo.
    albedo: dict[int, float] = field(default_factory=dict)

    def with_people(self, people: list[Person]) -> "Scene":
        """The same stage with other people in it (no people: the static part alone)."""
        return dataclasses.replace(self, people=list(people))

    def camera_from_floor(self) -> tuple[np.ndarray, np.ndarray]:
        """R, t with p_C = R p_F + t."""
        c, s = math.cos(self.camera_pitch), math.sin(self.camera_pitch)
        R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        return R, R @ np.array([0.0, self.camera_height, 0.0])

    def static_primitives(self) -> Primitives:
        """Floor, walls and clutter in the optical frame."""
        p = Primitives()
        if self.floor:
            p.planes.append((np.array([0.0, 1.0, 0.0]), 0.0, FLOOR))  # y_F = 0
        if self.back_wall_z is not None:
            p.planes.append((np.array([0.0, 0.0, 1.0]), float(self.back_wall_z), WALL))
        if self.side_wall_x is not None:
            sgn = 1.0 if self.side_wall_x > 0 else -1.0
            p.planes.append((np.array([sgn, 0.0, 0.0]), abs(float(self.side_wall_x)), WALL))
        p.boxes += [(c, R, hx, CLUTTER) for c, R, hx in self.boxes]
        R, t = self.camera_from_floor()
        return p.transformed(R, t)

    def people_in_camera(self, solids: bool = True) -> list[tuple[dict[str, np.ndarray], Primitives | None]]:
        """Per person: true joints and solids (None when solids=False) in the optical frame."""
        R, t = self.camera_from_floor()
        out = []
        for i, person in enumerate(self.people):
            J, prims = person_in_ground(person.subject, person.pose, i, solids)
            out.append(({k: R @ v + t for k, v in J.items()}, prims.transformed(R, t) if solids else None))
        return out


@dataclass
class Background:
    """Cached ideal render of a scene's static part (full frame); the scene must not move."""

    z: np.ndarray
    labels: np.ndarray

    @staticmethod
    def of(scene: Scene, sensor: Sensor) -> "Background":
        z, lab = render(scene.static_primitives(), sensor)
        return Background(z, lab)


@dataclass
class Frame:
    """One rendered sensor frame."""

    depth: np.ndarray  # (h, w) uint16 mm, 0 = no reading (the roi when one was given)
    bodies: list[dict]  # reported skeleton bodies: {"body_id", "joints": name -> [x, y, z]}
    joints: list[dict[str, np.ndarray]]  # true joints per person (optical frame)
    ideal: np.ndarray  # (h, w) float32 noiseless depth in metres, inf = nothing
    labels: np.ndarray  # (h, w) uint8 part labels (raycast.* codes)
    roi: tuple[int, int, int, int]  # (u0, v0, u1, v1) of depth within the full image


def noise_margin(sensor: Sensor) -> int:
    """Pixels of context the noise model needs beyond a roi (shadow casters lie toward the projector)."""
    return int(math.ceil(sensor.fx * abs(sensor.projector_x_m) / sensor.min_range_m)) + sensor.context_px


def default_albedo(label: int) -> float:
    """Near-infrared reflectance of a label code: skin 0.6, clothing 0.5, floor 0.35, wall 0.7, clutter 0.4."""
    if label >= PERSON_BASE:
        return 0.6 if (label - PERSON_BASE) % 4 in (RIGHT_HAND, LEFT_HAND) else 0.5
    return {FLOOR: 0.35, WALL: 0.7, CLUTTER: 0.4}.get(label, 0.5)


def albedo_image(labels: np.ndarray, overrides: dict[int, float]) -> np.ndarray:
    """Per-pixel albedo (float32) of a label image."""
    lut = np.array([overrides.get(i, default_albedo(i)) for i in range(256)], dtype=np.float32)
    return lut[labels]


def render_frame(scene: Scene, sensor: Sensor, rng: np.random.Generator,
                 skeleton: SkeletonModel | None = None, roi: tuple[int, int, int, int] | None = None,
                 background: Background | None = None, dropout: bool = False,
                 moving_boxes: list = ()) -> Frame:
    """Render depth (with sensor noise), the tracker's skeletons and the truth of one frame.

    roi = (u0, v0, u1, v1) renders only that window (pixels outside the image read 0), with enough
    context around it for the noise model. Without a skeleton model, bodies is [] (datasets draw
    their own single-frame skeleton errors with SkeletonModel.single). moving_boxes: clutter that
    moves (centre, R, half-extents in the floor frame, e.g. a carried object), never cached.
    """
    W, H = sensor.width, sensor.height
    roi = roi or (0, 0, W, H)
    u0, v0, u1, v1 = roi
    m, c = noise_margin(sensor), sensor.context_px
    lm, rm = (c, m) if sensor.projector_x_m >= 0 else (m, c)
    # The rendered window: the roi plus noise context, clipped to the image.
    ru0, rv0 = max(0, u0 - lm), max(0, v0 - c)
    ru1, rv1 = min(W, u1 + rm), min(H, v1 + c)
    people = scene.people_in_camera()
    out_depth = np.zeros((v1 - v0, u1 - u0), dtype=np.uint16)
    out_ideal = np.full((v1 - v0, u1 - u0), np.inf, dtype=np.float32)
    out_lab = np.zeros((v1 - v0, u1 - u0), dtype=np.uint8)
    if ru0 < ru1 and rv0 < rv1:
        if background is not None:
            z = background.z[rv0:rv1, ru0:ru1].copy()
            lab = background.labels[rv0:rv1, ru0:ru1].copy()
            prims = Primitives()
        else:
            z = lab = None
            prims = scene.static_primitives()
        for _, p in people:
            prims.extend(p)
        if moving_boxes:
            R, t = scene.camera_from_floor()
            prims.extend(Primitives(boxes=[(c, Q, hx, CLUTTER) for c, Q, hx in moving_boxes]).transformed(R, t))
        z, lab = render(prims, sensor, (ru0, rv0, ru1, rv1), z, lab)
        albedo = albedo_image(lab, scene.albedo) if sensor.kind == "tof" else None
        depth = apply_noise(z, sensor, rng, (ru0, rv0), albedo)
        # Paste the roi part of the rendered window.
        cu0, cv0 = max(u0, ru0), max(v0, rv0)
        cu1, cv1 = min(u1, ru1), min(v1, rv1)
        if cu0 < cu1 and cv0 < cv1:
            src = (slice(cv0 - rv0, cv1 - rv0), slice(cu0 - ru0, cu1 - ru0))
            dst = (slice(cv0 - v0, cv1 - v0), slice(cu0 - u0, cu1 - u0))
            out_depth[dst], out_ideal[dst], out_lab[dst] = depth[src], z[src], lab[src]
    joints = [j for j, _ in people]
    bodies = []
    if skeleton is not None:
        bodies = skeleton.step([(i, j, scene.people[i].pose.yaw) for i, j in enumerate(joints)], sensor, dropout)
    return Frame(out_depth, bodies, joints, out_ideal, out_lab, roi)

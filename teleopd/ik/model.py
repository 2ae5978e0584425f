"""Robot model: a URDF loaded with Pinocchio and reduced to the chain that moves the end effector."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from teleopd.config import RobotConfig
from teleopd.robots import default_urdf_path

# Used when a URDF gives no usable velocity limit (0, missing or infinite); a cautious arm speed.
FALLBACK_VELOCITY = math.pi / 2
# Continuous joints become revolute joints with this range, so every joint has nq == nv == 1.
CONTINUOUS_RANGE = 2 * math.pi


class RobotModelError(ValueError):
    """The robot description cannot drive an arm; the message says why."""


@dataclass(frozen=True, eq=False)
class Robot:
    """An arm: the chain from the URDF root to `ee_frame`, with limits and a comfortable posture."""

    name: str
    urdf_text: str
    ee_frame: str
    joint_names: list[str]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    neutral: np.ndarray
    model: pin.Model  # reduced to `joint_names`; other joints are locked at their neutral value
    frame_id: int

    @property
    def names(self) -> list[str]:
        """Commanded joint names (the JointCommand `names`), root first."""
        return self.joint_names

    @property
    def nq(self) -> int:
        """Number of commanded joints."""
        return len(self.joint_names)

    @property
    def position_only(self) -> bool:
        """True when the chain has fewer than 6 joints: orientation goals are ignored."""
        return self.nq < 6

    @classmethod
    def load(
        cls,
        urdf_path: str | None = None,
        ee_frame: str = "tool0",
        joints: list[str] | None = None,
        neutral: list[float] | None = None,
    ) -> Robot:
        """Load a URDF file ("" or None = the shipped arm); raise RobotModelError if unusable."""
        path = urdf_path or default_urdf_path()
        try:
            text = Path(path).read_text()
        except OSError as e:
            raise RobotModelError(f"robot URDF {path}: cannot read ({e.strerror})") from e
        return cls.from_text(text, ee_frame, joints, neutral, source=path)

    @classmethod
    def from_config(cls, cfg: RobotConfig) -> Robot:
        """Load the robot a [bindings.robot] config section describes."""
        return cls.load(cfg.urdf or None, cfg.ee_frame, cfg.joints or None, cfg.neutral or None)

    @classmethod
    def from_text(
        cls,
        urdf_text: str,
        ee_frame: str = "tool0",
        joints: list[str] | None = None,
        neutral: list[float] | None = None,
        source: str = "<urdf>",
    ) -> Robot:
        """Build the robot from URDF text; see `load`."""
        full, renamed = _parse(urdf_text, source)
        frame_id = _find_frame(full, ee_frame, source)
        chain = _chain(full, full.frames[frame_id].parentJoint)
        if not chain:
            raise RobotModelError(f"robot URDF {source}: no movable joint between the root and frame {ee_frame!r}")
        names = [renamed.get(full.names[j], full.names[j]) for j in chain]
        if joints:
            unknown = [j for j in joints if j not in names]
            if unknown:
                raise RobotModelError(
                    f"robot URDF {source}: joint {unknown[0]!r} is not on the chain to {ee_frame!r} "
                    f"(chain: {', '.join(names)})"
                )
            chain = [j for j, name in zip(chain, names) if name in joints]
            names = [name for name in names if name in joints]
        for j in chain:
            jm = full.joints[j]
            if jm.nq != 1 or jm.nv != 1:
                name = renamed.get(full.names[j], full.names[j])
                raise RobotModelError(
                    f"robot URDF {source}: joint {name!r} ({jm.shortname()}) is not a 1-DOF revolute or prismatic joint"
                )
        locked = [j for j in range(1, full.njoints) if j not in chain]
        lo, hi = _finite(full.lowerPositionLimit, -1.0), _finite(full.upperPositionLimit, 1.0)
        q_ref = np.clip(pin.neutral(full), lo, hi)  # locked joints (fingers, ...) sit at zero or their bound
        model = pin.buildReducedModel(full, locked, q_ref) if locked else full
        lower, upper = _position_limits(model)
        velocity = np.array(model.velocityLimit, dtype=float)
        velocity[~np.isfinite(velocity) | (velocity <= 0)] = FALLBACK_VELOCITY
        reduced_frame = model.getFrameId(full.frames[frame_id].name, full.frames[frame_id].type)
        if neutral:
            q0 = np.asarray(neutral, dtype=float)
            if q0.shape != (len(names),):
                raise RobotModelError(f"robot.neutral: {len(q0)} values for {len(names)} joints ({', '.join(names)})")
            if np.any(q0 < lower) or np.any(q0 > upper):
                raise RobotModelError("robot.neutral: outside the joint limits")
        else:
            q0 = comfortable_posture(model, reduced_frame, lower, upper)
        robot_name = full.name or Path(source).stem
        return cls(robot_name, urdf_text, ee_frame, names, lower, upper, velocity, q0, model, reduced_frame)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and rotation (3, 3) of the end-effector frame in the base frame."""
        data = self._fk_data
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        placement = data.oMf[self.frame_id]
        return placement.translation.copy(), placement.rotation.copy()

    @property
    def _fk_data(self) -> pin.Data:
        data = self.__dict__.get("_data")
        if data is None:
            data = self.model.createData()
            object.__setattr__(self, "_data", data)
        return data


def comfortable_posture(model: pin.Model, frame_id: int, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Mid-range posture, nudged away from singularities (a mid-range UR5 is stretched out straight)."""
    mid = 0.5 * (lower + upper)
    half = 0.5 * (upper - lower)
    data = model.createData()

    def score(q: np.ndarray) -> float:
        return _conditioning(model, data, frame_id, q) - 1.0 * float(np.mean(((q - mid) / half) ** 2))

    # Coordinate hill climb from mid-range: joints that do not change the conditioning stay centred,
    # and the result is deterministic for a given URDF.
    best, best_score = mid.copy(), score(mid)
    for step in (0.25, 0.1, 0.04):
        improved = True
        while improved:
            improved = False
            for i in range(len(mid)):
                for sign in (1.0, -1.0):
                    q = best.copy()
                    q[i] = np.clip(q[i] + sign * step * half[i], mid[i] - 0.6 * half[i], mid[i] + 0.6 * half[i])
                    s = score(q)
                    if s > best_score + 1e-9:
                        best, best_score, improved = q, s, True
    return best


def _conditioning(model: pin.Model, data: pin.Data, frame_id: int, q: np.ndarray) -> float:
    """Mean log singular value of the task Jacobian (angular rows scaled by 0.3 m): 0 at no singularity."""
    J = pin.computeFrameJacobian(model, data, q, frame_id, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)
    task = J[:3] if model.nv < 6 else np.vstack([J[:3], 0.3 * J[3:]])
    return float(np.mean(np.log(np.linalg.svd(task, compute_uv=False) + 1e-3)))


def _parse(urdf_text: str, source: str) -> tuple[pin.Model, dict[str, str]]:
    """Pinocchio model of the URDF, and {internal joint name: URDF joint name} for renamed joints."""
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as e:
        raise RobotModelError(f"robot URDF {source}: not valid XML ({e})") from e
    if root.tag != "robot":
        raise RobotModelError(f"robot URDF {source}: root element is <{root.tag}>, expected <robot>")
    changed = False
    links = {link.get("name") for link in root.iter("link")}
    renamed: dict[str, str] = {}
    for joint in root.iter("joint"):
        name = joint.get("name", "")
        if name in links:
            # Why: a joint named like a link (SO-100 "gripper") makes Pinocchio's frame lookups ambiguous.
            internal = f"{name}__joint"
            joint.set("name", internal)
            renamed[internal] = name
            for mimic in root.iter("mimic"):
                if mimic.get("joint") == name:
                    mimic.set("joint", internal)
            changed = True
        if joint.get("type") == "continuous":
            # Why: Pinocchio models continuous joints as (cos, sin) pairs; a wide revolute joint keeps
            # one number per joint everywhere (commands, limits, solver).
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="0", velocity="0")
            limit.set("lower", str(-CONTINUOUS_RANGE))
            limit.set("upper", str(CONTINUOUS_RANGE))
            changed = True
    text = ET.tostring(root, encoding="unicode") if changed else urdf_text
    try:
        return pin.buildModelFromXML(text), renamed
    except Exception as e:  # Pinocchio raises plain ValueError/RuntimeError with the parser's words
        raise RobotModelError(f"robot URDF {source}: Pinocchio cannot build a model ({e})") from e


def _find_frame(model: pin.Model, name: str, source: str) -> int:
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        raise RobotModelError(
            f"robot URDF {source}: no frame {name!r} (links: {', '.join(links[-8:])}); set robot.ee_frame"
        )
    # A link and a joint may share a name (Z1, SO-100): the link is the end effector.
    bodies = [i for i in matches if model.frames[i].type == pin.FrameType.BODY]
    return (bodies or matches)[0]


def _chain(model: pin.Model, joint_id: int) -> list[int]:
    """Joint ids from the root to `joint_id`, root first."""
    chain = []
    while joint_id > 0:
        chain.append(joint_id)
        joint_id = model.parents[joint_id]
    return chain[::-1]


def _position_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    bad = ~np.isfinite(lower) | ~np.isfinite(upper) | (lower >= upper)
    # A joint without a usable range gets one turn each way rather than an unbounded solver variable.
    lower[bad], upper[bad] = -CONTINUOUS_RANGE, CONTINUOUS_RANGE
    return lower, upper


def _finite(x: np.ndarray, fill: float) -> np.ndarray:
    x = np.array(x, dtype=float)
    x[~np.isfinite(x)] = fill
    return x

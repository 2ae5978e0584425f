"""Physical plausibility of decoded sensor messages: joints in the sensor's range, human bones, sane intrinsics.

A message can be schema-valid and still be physically absurd (a body at z = -1e12 m, a principal point at
1e300 px). Such a message is refused at the edge, before any stage sees it, as `Implausible` with a kind
(the Status counter name) and a text naming the field, the value and the bound. In a SkeletonFrame each body is
judged alone: an absurd body among plausible ones is taken out of the message (its id kept in
`WITHHELD`, so the user stage does not hand control to a bystander because the operator's body glitched) and
the rest goes on; the message is refused only when no body is left. The bounds do not assume a
particular sensor: the intrinsics are judged by the field of view they give over the message's own image
size, so 640×480 at f≈580, 848×480 at f≈425 and 640×576 at f≈504 all pass.
"""

from __future__ import annotations

import math

import numpy as np

from .config import PlausibilityConfig
from .messages import JOINT_NAMES, MessageError

__all__ = ["BONES", "WITHHELD", "Implausible", "check", "check_body", "check_depth", "check_skeleton"]

# (parent, child, longest plausible length in metres): a 2.1 m adult, in the most generous convention
# among trackers (Kinect v1/v2, Azure Kinect body tracking mapped to these 20 names, where "spine" may be
# the navel or the chest). Config `bone_margin_m` is added for tracker noise.
BONES = (
    ("hip_center", "spine", 0.40), ("spine", "shoulder_center", 0.45), ("shoulder_center", "head", 0.35),
    ("shoulder_center", "shoulder_left", 0.30), ("shoulder_left", "elbow_left", 0.42),
    ("elbow_left", "wrist_left", 0.36), ("wrist_left", "hand_left", 0.20),
    ("shoulder_center", "shoulder_right", 0.30), ("shoulder_right", "elbow_right", 0.42),
    ("elbow_right", "wrist_right", 0.36), ("wrist_right", "hand_right", 0.20),
    ("hip_center", "hip_left", 0.25), ("hip_left", "knee_left", 0.60), ("knee_left", "ankle_left", 0.58),
    ("ankle_left", "foot_left", 0.25),
    ("hip_center", "hip_right", 0.25), ("hip_right", "knee_right", 0.60), ("knee_right", "ankle_right", 0.58),
    ("ankle_right", "foot_right", 0.25),
)  # fmt: skip
_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
_PARENT = np.array([_INDEX[p] for p, _, _ in BONES])
_CHILD = np.array([_INDEX[c] for _, c, _ in BONES])
_MAX_BONE = np.array([m for _, _, m in BONES])
_HIP_CENTER, _SHOULDER_CENTER = _INDEX["hip_center"], _INDEX["shoulder_center"]
WITHHELD = "withheld_body_ids"  # key the check adds to a SkeletonFrame it took implausible bodies out of


class Implausible(MessageError):
    """A schema-valid message outside the physical bounds; `kind` is its Status counter name."""


def check(msg: dict, cfg: PlausibilityConfig) -> list[Implausible]:
    """Judge a decoded DepthFrame or SkeletonFrame (other types pass); the bodies taken out, or raise Implausible."""
    if not cfg.enabled:
        return []
    if msg["schema"] == "teleop.SkeletonFrame":
        return check_skeleton(msg, cfg)
    if msg["schema"] == "teleop.DepthFrame":
        check_depth(msg, cfg)
    return []


def check_skeleton(msg: dict, cfg: PlausibilityConfig) -> list[Implausible]:
    """Take implausible bodies out of `msg` (ids under WITHHELD) and return why; raise if none is left."""
    errors, kept, withheld = [], [], []
    for i, body in enumerate(msg["bodies"]):
        try:
            check_body(body, f"bodies[{i}] (body_id {body['body_id']})", cfg)
            kept.append(body)
        except Implausible as e:
            errors.append(e)
            withheld.append(body["body_id"])
    if errors and not kept:
        raise errors[0]
    if errors:
        msg["bodies"], msg[WITHHELD] = kept, withheld
    return errors


def check_body(body: dict, where: str, cfg: PlausibilityConfig) -> None:
    """One body: joints within the sensor's range, bones of human length, not collapsed."""
    longest = _MAX_BONE + cfg.bone_margin_m
    p = np.array([body["joints"][name] for name in JOINT_NAMES], dtype=np.float64)  # (20, 3), finite
    _check_range(p, where, cfg)
    d = p[_CHILD] - p[_PARENT]  # joints are within range by now: no overflow
    bones = np.sqrt(np.einsum("ij,ij->i", d, d))
    j = int(np.argmax(bones - longest))
    if not bones[j] <= longest[j]:
        raise Implausible("bone_length", f"{where}: {_bone(j)} is {bones[j]:.3g} m, longer than a human's "
                                         f"{longest[j]:.2f} m")
    j = int(np.argmin(bones))
    if bones[j] < cfg.min_bone_m:
        raise Implausible("degenerate_body", f"{where}: {_bone(j)} is {bones[j]:.3g} m long "
                                             f"(< {cfg.min_bone_m} m: coincident joints)")
    torso = math.dist(p[_SHOULDER_CENTER], p[_HIP_CENTER])
    if torso < cfg.min_torso_m:
        raise Implausible("degenerate_body", f"{where}: hip_center to shoulder_center is {torso:.3g} m "
                                             f"(< {cfg.min_torso_m} m: not a human torso)")


def _check_range(p: np.ndarray, where: str, cfg: PlausibilityConfig) -> None:
    z = p[:, 2]
    if z.min() < cfg.min_depth_m or z.max() > cfg.max_depth_m:
        j = int(np.flatnonzero((z < cfg.min_depth_m) | (z > cfg.max_depth_m))[0])
        raise Implausible("joint_range", f"{where}.{JOINT_NAMES[j]}: z = {z[j]:.6g} m outside the sensor's range "
                                         f"[{cfg.min_depth_m}, {cfg.max_depth_m}] m")
    lateral = np.abs(p[:, :2])
    if lateral.max() > cfg.max_lateral_m:
        j, axis = (int(v) for v in np.argwhere(lateral > cfg.max_lateral_m)[0])
        raise Implausible("joint_range", f"{where}.{JOINT_NAMES[j]}: {'xy'[axis]} = {p[j, axis]:.6g} m beyond "
                                         f"±{cfg.max_lateral_m} m of the optical axis")


def _bone(j: int) -> str:
    return f"bone {BONES[j][0]}-{BONES[j][1]}"


def check_depth(msg: dict, cfg: PlausibilityConfig) -> None:
    """Intrinsics: a field of view within the band on each axis, the principal point inside the image."""
    k, w, h = msg["intrinsics"], msg["width"], msg["height"]
    for f_name, size, axis in (("fx", w, "horizontal"), ("fy", h, "vertical")):
        fov = math.degrees(2.0 * math.atan2(0.5 * size, k[f_name]))
        if not cfg.min_fov_deg <= fov <= cfg.max_fov_deg:
            raise Implausible("focal_length", f"intrinsics.{f_name}: {k[f_name]:.6g} px gives a {fov:.3g}° {axis} "
                                              f"field of view over {size} px, outside [{cfg.min_fov_deg}, "
                                              f"{cfg.max_fov_deg}]°")
    for c_name, size, dim in (("cx", w, "width"), ("cy", h, "height")):
        if not 0.0 <= k[c_name] <= size:
            raise Implausible("principal_point", f"intrinsics.{c_name}: {k[c_name]:.6g} px outside the image "
                                                 f"[0, {size}] ({dim})")

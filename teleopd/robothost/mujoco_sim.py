"""`--driver mujoco`: the daemon's own URDF simulated in MuJoCo, with position servos, gravity and joint limits."""

from __future__ import annotations

import math
import re

import numpy as np

from ..ik.model import Robot
from .driver import DriverError, Measured, clamp_opening

__all__ = ["MujocoDriver", "urdf_for_mujoco"]

# The <mujoco> extension element MuJoCo's URDF importer reads: keep visual geometry (the shipped arm has
# no <collision> elements), keep fixed-joint bodies such as tool0, and tolerate the placeholder inertias.
SUBSTEPS = 2  # physics steps per setpoint update inside one (late) control cycle
COMPILER = '<mujoco><compiler discardvisual="false" fusestatic="false" balanceinertia="true"/></mujoco>'


def urdf_for_mujoco(urdf_text: str) -> str:
    """URDF text with MuJoCo's <compiler> element; meshes must be absolute paths or beside the URDF."""
    if "<mujoco>" in urdf_text:
        return urdf_text
    out, n = re.subn(r"(<robot\b[^>]*>)", lambda m: m.group(1) + COMPILER, urdf_text, count=1)
    if n != 1:
        raise DriverError("URDF: no <robot> element")
    return out


class MujocoDriver:
    """A simulated arm: PD servos with velocity feed-forward and gravity compensation, torque-limited.

    Each servo applies kp (q* - q) + kd (qd* - qd) + g(q), clamped to the URDF effort limit, with a
    reflected rotor inertia (armature) as geared arms have; gravity acts on every link. Joints outside the
    arm chain (the gripper fingers) are driven to their open or closed end by the gripper opening.
    """

    name = "mujoco"

    def __init__(self, urdf_text: str, ee_frame: str = "tool0", timestep_s: float = 0.002, rate_hz: float = 250.0,
                 kp: float = 400.0, kd: float = 40.0, armature: float = 0.05, gravity_compensation: bool = True):
        import mujoco

        self._mj = mujoco
        try:
            robot = Robot.from_text(urdf_text, ee_frame)
            spec = mujoco.MjSpec.from_string(urdf_for_mujoco(urdf_text))
        except Exception as e:  # RobotModelError, or MuJoCo's parse error
            raise DriverError(f"URDF does not load: {e}") from e
        spec.option.timestep = timestep_s
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        if gravity_compensation:
            for body in spec.bodies:
                body.gravcomp = 1.0
        efforts = _effort_limits(urdf_text)
        for joint in spec.joints:
            if joint.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                continue
            joint.armature = armature
            joint.actgravcomp = gravity_compensation  # the servo carries the gravity load, within its torque
            effort = efforts.get(joint.name, math.inf)
            if math.isfinite(effort) and effort > 0:
                joint.actfrclimited = True
                joint.actfrcrange = [-effort, effort]
            pos = spec.add_actuator()
            pos.name, pos.target, pos.trntype = f"{joint.name}/position", joint.name, mujoco.mjtTrn.mjTRN_JOINT
            pos.set_to_position(kp=kp, kv=0.0)
            vel = spec.add_actuator()
            vel.name, vel.target, vel.trntype = f"{joint.name}/velocity", joint.name, mujoco.mjtTrn.mjTRN_JOINT
            vel.set_to_velocity(kv=kd)
        try:
            self.model = spec.compile()
        except Exception as e:
            raise DriverError(f"MuJoCo cannot compile the URDF: {e}") from e
        self.data = mujoco.MjData(self.model)
        self.joint_names = list(robot.joint_names)
        self.lower, self.upper = robot.lower.copy(), robot.upper.copy()
        self.max_velocity = robot.velocity.copy()
        self.period_s = 1.0 / rate_hz
        self.neutral = robot.neutral.copy()
        model = self.model
        names = [model.joint(j).name for j in range(model.njnt)]
        self._qadr = np.array([model.jnt_qposadr[names.index(n)] for n in self.joint_names])
        self._dadr = np.array([model.jnt_dofadr[names.index(n)] for n in self.joint_names])
        self._pos_act = np.array([model.actuator(f"{n}/position").id for n in self.joint_names])
        self._vel_act = np.array([model.actuator(f"{n}/velocity").id for n in self.joint_names])
        # Gripper joints: actuated joints off the arm chain; open = the end of their range furthest from zero.
        self._grip: list[tuple[int, int, float, float]] = []  # (actuator, qpos address, closed end, open end)
        for j, name in enumerate(names):
            if name in self.joint_names or int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                continue
            lo, hi = model.jnt_range[j]
            closed_end, open_end = (lo, hi) if abs(hi) >= abs(lo) else (hi, lo)
            self._grip.append((model.actuator(f"{name}/position").id, model.jnt_qposadr[j], closed_end, open_end))
        self._opening = 1.0
        self.sim_time_s = 0.0

    def open(self) -> Measured:
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr] = self.neutral
        self.data.ctrl[self._pos_act] = self.neutral
        self._set_gripper(self._opening)
        for act, adr, _, _ in self._grip:
            self.data.qpos[adr] = self.data.ctrl[act]
        mj.mj_forward(self.model, self.data)
        return self.read()

    def cycle(self, q: np.ndarray, qd: np.ndarray, gripper: float | None, dt: float) -> None:
        if gripper is not None:
            self._set_gripper(gripper)
        # Advance simulated time with the wall clock. A late cycle simulates the whole gap (up to 0.1 s)
        # with the setpoint ramping from the last one to this one, as a drive interpolating its setpoints
        # would, rather than holding the old setpoint and jumping at the end.
        steps = int(round(min(max(dt, 0.0), 0.1) / self.model.opt.timestep))
        q_from = self.data.ctrl[self._pos_act].copy()
        for k in range(1, steps + 1, SUBSTEPS):
            n = min(SUBSTEPS, steps + 1 - k)
            self.data.ctrl[self._pos_act] = q_from + (q - q_from) * min(1.0, (k + n - 1) / steps)
            self.data.ctrl[self._vel_act] = qd
            self._mj.mj_step(self.model, self.data, n)
        self.data.ctrl[self._pos_act] = q
        self.data.ctrl[self._vel_act] = qd
        self.sim_time_s += steps * self.model.opt.timestep

    def _set_gripper(self, opening: float) -> None:
        self._opening = clamp_opening(opening)
        for act, _, closed_end, open_end in self._grip:
            self.data.ctrl[act] = closed_end + self._opening * (open_end - closed_end)

    def read(self) -> Measured:
        d = self.data
        gripper = None
        if self._grip:
            fractions = [(d.qpos[adr] - closed) / (opened - closed) for _, adr, closed, opened in self._grip]
            gripper = clamp_opening(float(np.mean(fractions)))
        return Measured(positions=d.qpos[self._qadr].copy(), velocities=d.qvel[self._dadr].copy(),
                        efforts=d.qfrc_actuator[self._dadr].copy(), gripper=gripper)

    def close(self) -> None:
        pass


def _effort_limits(urdf_text: str) -> dict[str, float]:
    """URDF <limit effort> per joint name."""
    import xml.etree.ElementTree as ET

    out = {}
    for joint in ET.fromstring(urdf_text).iter("joint"):
        limit = joint.find("limit")
        if limit is not None and limit.get("effort"):
            out[joint.get("name")] = float(limit.get("effort"))
    return out

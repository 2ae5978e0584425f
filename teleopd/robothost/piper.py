"""`--driver piper`: an AgileX Piper over CAN through piper-sdk (joint control in MOVE J, 0.001° units)."""

from __future__ import annotations

import math
import time

import numpy as np

from .driver import DriverError, Measured, clamp_opening

__all__ = ["PiperDriver", "to_millidegrees", "JOINT_NAMES", "LOWER", "UPPER"]

JOINT_NAMES = [f"joint{i}" for i in range(1, 7)]  # as in AgileX's piper_description URDF
# The joint ranges piper-sdk documents for JointCtrl, rad.
LOWER = np.array([-2.6179, 0.0, -2.967, -1.745, -1.22, -2.09439])
UPPER = np.array([2.6179, 3.14, 0.0, 1.745, 1.22, 2.09439])
MAX_VELOCITY = 3.0  # rad/s, a cautious cap under the joints' rated 180 deg/s
CAN_CONTROL, MOVE_J, POSITION_VELOCITY = 0x01, 0x01, 0x00  # MotionCtrl_2 arguments
GRIPPER_ENABLE = 0x01


def to_millidegrees(q: np.ndarray) -> list[int]:
    """Radians to the Piper's integer joint units (0.001°)."""
    return [int(round(math.degrees(float(x)) * 1000.0)) for x in q]


class PiperDriver:
    """Streams joint targets at the servo rate (0x151 mode, 0x155-0x157 joints, 0x159 gripper) and reads
    joint feedback (0x2A5-0x2A7), motor speed and torque (0x251-0x256), gripper (0x2A8) and status (0x2A1)."""

    name = "piper"

    def __init__(self, channel: str = "can0", interface: str = "socketcan", rate_hz: float = 200.0,
                 speed_percent: int = 100, gripper_open_m: float = 0.07, gripper_effort_nm: float = 1.0,
                 enable_timeout_s: float = 5.0, feedback_timeout_s: float = 0.1):
        if not 0 < speed_percent <= 100:
            raise DriverError(f"--speed: {speed_percent} is not a percentage in 1..100")
        self.channel, self.interface = channel, interface
        self.joint_names = list(JOINT_NAMES)
        self.lower, self.upper = LOWER.copy(), UPPER.copy()
        self.max_velocity = np.full(6, MAX_VELOCITY)
        self.period_s = 1.0 / rate_hz
        self.speed_percent = int(speed_percent)
        self.gripper_open_m = gripper_open_m
        self.gripper_effort = int(round(min(max(gripper_effort_nm, 0.0), 5.0) * 1000))  # 0.001 N m
        self.enable_timeout_s = enable_timeout_s
        self.feedback_timeout_s = feedback_timeout_s
        self._arm = None

    def open(self) -> Measured:
        try:
            from piper_sdk import C_PiperInterface_V2
        except ImportError as e:
            raise DriverError("the piper driver needs piper-sdk and python-can: pip install 'teleopd[piper]'") from e
        try:
            arm = C_PiperInterface_V2(self.channel, judge_flag=False, can_auto_init=False)
            arm.CreateCanBus(self.channel, bustype=self.interface, judge_flag=False)
            arm.ConnectPort()
        except (ConnectionError, OSError, ValueError) as e:
            raise DriverError(f"piper: cannot open CAN {self.interface}:{self.channel} ({e})") from e
        self._arm = arm
        deadline = time.monotonic() + self.enable_timeout_s
        while not arm.EnablePiper():  # sends the enable frame (0x471) until every motor reports enabled
            if time.monotonic() > deadline:
                raise DriverError(f"piper: motors not enabled within {self.enable_timeout_s:g} s "
                                  f"(no arm on {self.interface}:{self.channel}, or it is in an error state)")
            time.sleep(0.01)
        arm.MotionCtrl_2(CAN_CONTROL, MOVE_J, self.speed_percent, POSITION_VELOCITY)
        arm.GripperCtrl(0, self.gripper_effort, GRIPPER_ENABLE, 0)
        return self.read()

    def cycle(self, q: np.ndarray, qd: np.ndarray, gripper: float | None, dt: float) -> None:
        arm = self._arm
        # The mode frame goes with every target, as AgileX's joint-control example does: a controller that
        # dropped to standby (e.g. after a teach-pendant action) takes CAN commands again at once.
        arm.MotionCtrl_2(CAN_CONTROL, MOVE_J, self.speed_percent, POSITION_VELOCITY)
        arm.JointCtrl(*to_millidegrees(np.clip(q, self.lower, self.upper)))
        if gripper is not None:
            width_um = int(round(clamp_opening(gripper) * self.gripper_open_m * 1e6))  # 0.001 mm
            arm.GripperCtrl(width_um, self.gripper_effort, GRIPPER_ENABLE, 0)

    def read(self) -> Measured:
        arm = self._arm
        joints = arm.GetArmJointMsgs()
        js = joints.joint_state
        q = np.radians(np.array([js.joint_1, js.joint_2, js.joint_3, js.joint_4, js.joint_5, js.joint_6]) / 1000.0)
        high = arm.GetArmHighSpdInfoMsgs()
        motors = [high.motor_1, high.motor_2, high.motor_3, high.motor_4, high.motor_5, high.motor_6]
        qd = np.array([m.motor_speed for m in motors]) / 1000.0  # 0.001 rad/s
        effort = np.array([m.effort for m in motors]) / 1000.0  # 0.001 N m
        grip = arm.GetArmGripperMsgs().gripper_state
        width_m = max(grip.grippers_angle, 0) / 1e6
        state, message = "ok", ""
        age = time.time() - joints.time_stamp
        status = arm.GetArmStatus().arm_status
        code = int(status.arm_status.value) if hasattr(status.arm_status, "value") else int(status.arm_status)
        if joints.time_stamp == 0 or age > self.feedback_timeout_s:
            state, message = "disconnected", (f"no joint feedback on {self.interface}:{self.channel}"
                                              + ("" if joints.time_stamp == 0 else f" for {age:.2f} s"))
        elif code == 0x01:
            state, message = "estop", "emergency stop (arm_status 0x01)"
        elif code in (0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0E, 0x0F):
            state, message = "fault", f"arm_status 0x{code:02X} {getattr(status.arm_status, 'name', '')}".strip()
        return Measured(positions=q, velocities=qd, efforts=effort, gripper=clamp_opening(width_m / self.gripper_open_m),
                        gripper_width_m=width_m, state=state, message=message)

    def close(self) -> None:
        # The arm keeps its last target when the stream stops; it is not disabled (that would drop it).
        if self._arm is not None:
            self._arm.DisconnectPort()
            self._arm = None

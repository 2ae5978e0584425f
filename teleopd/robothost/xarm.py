"""`--driver xarm`: a UFACTORY xArm 5/6/7 through xarm-python-sdk in servo mode (mode 1, set_servo_angle_j)."""

from __future__ import annotations

import math
import time

import numpy as np

from .driver import DriverError, Measured, clamp_opening

__all__ = ["XArmDriver", "joint_names"]

# xArm 6 joint ranges, rad (UFACTORY user manual); xArm 5 and 7 differ in count, the 6's ranges are kept
# per joint position as a cautious common set.
LIMITS = {
    5: [(-2 * math.pi, 2 * math.pi), (-2.059, 2.0944), (-3.927, 0.19198), (-1.69297, math.pi), (-2 * math.pi, 2 * math.pi)],
    6: [(-2 * math.pi, 2 * math.pi), (-2.059, 2.0944), (-3.927, 0.19198), (-2 * math.pi, 2 * math.pi),
        (-1.69297, math.pi), (-2 * math.pi, 2 * math.pi)],
    7: [(-2 * math.pi, 2 * math.pi), (-2.059, 2.0944), (-2 * math.pi, 2 * math.pi), (-0.19198, 3.927),
        (-2 * math.pi, 2 * math.pi), (-1.69297, math.pi), (-2 * math.pi, 2 * math.pi)],
}
MAX_VELOCITY = math.pi  # rad/s, the xArm joint speed limit (180 deg/s)
GRIPPER_OPEN = 850  # xArm gripper position units: 850 fully open, 0 closed
SERVO_MODE, READY = 1, 0
ESTOP_ERRORS = (1, 2, 3)  # controller error codes of the emergency-stop buttons and IO
STATE_STOPPED = 4
GRIPPER_READ_S = 0.1  # the gripper position is a request/reply, not in the report stream: read it at 10 Hz


def joint_names(dof: int) -> list[str]:
    """joint1..jointN, as in xarm_description."""
    return [f"joint{i}" for i in range(1, dof + 1)]


class XArmDriver:
    """Servo mode: set_servo_angle_j every cycle (the controller executes the newest one only)."""

    name = "xarm"

    def __init__(self, host: str, dof: int = 6, rate_hz: float = 100.0, gripper: bool = True, api=None):
        if dof not in LIMITS:
            raise DriverError(f"--dof: xArm has 5, 6 or 7 joints, got {dof}")
        self.host, self.dof = host, dof
        self.joint_names = joint_names(dof)
        self.lower = np.array([lo for lo, _ in LIMITS[dof]])
        self.upper = np.array([hi for _, hi in LIMITS[dof]])
        self.max_velocity = np.full(dof, MAX_VELOCITY)
        self.period_s = 1.0 / rate_hz
        self.has_gripper = gripper
        self._api = api  # the XArmAPI class; None = xarm-python-sdk's
        self._arm = None
        self._gripper_sent: int | None = None
        self._gripper: float | None = None
        self._gripper_read_s = -math.inf

    def open(self) -> Measured:
        if self._api is None:
            try:
                from xarm.wrapper import XArmAPI
            except ImportError as e:
                raise DriverError("the xarm driver needs xarm-python-sdk: pip install 'teleopd[xarm]'") from e
            self._api = XArmAPI
        arm = self._api(self.host, is_radian=True)
        if not arm.connected:
            raise DriverError(f"xarm: cannot connect to {self.host}")
        self._arm = arm
        arm.clean_warn()
        arm.clean_error()
        arm.motion_enable(enable=True)
        arm.set_mode(SERVO_MODE)
        arm.set_state(state=READY)
        if self.has_gripper:
            arm.set_gripper_mode(0)
            arm.set_gripper_enable(True)
        return self.read()

    def cycle(self, q: np.ndarray, qd: np.ndarray, gripper: float | None, dt: float) -> None:
        arm = self._arm
        arm.set_servo_angle_j([float(x) for x in np.clip(q, self.lower, self.upper)], is_radian=True)
        if self.has_gripper and gripper is not None:
            pos = int(round(clamp_opening(gripper) * GRIPPER_OPEN))
            if pos != self._gripper_sent:  # a gripper move is a slow request: only when the target changes
                arm.set_gripper_position(pos, wait=False)
                self._gripper_sent = pos

    def read(self) -> Measured:
        arm = self._arm
        n = self.dof
        q = np.array(arm.angles[:n], dtype=float)
        qd = np.array(arm.realtime_joint_speeds[:n], dtype=float)
        efforts = np.array(arm.joints_torque[:n], dtype=float)
        state, message = "ok", ""
        if not arm.connected:
            state, message = "disconnected", f"connection to {self.host} lost"
        elif arm.error_code in ESTOP_ERRORS:
            state, message = "estop", f"controller error C{arm.error_code}: emergency stop"
        elif arm.error_code:
            state, message = "fault", f"controller error C{arm.error_code}"
        elif arm.state == STATE_STOPPED or arm.mode != SERVO_MODE:
            state, message = "fault", f"not in servo mode (state {arm.state}, mode {arm.mode})"
        if self.has_gripper and time.monotonic() - self._gripper_read_s >= GRIPPER_READ_S:
            self._gripper_read_s = time.monotonic()
            code, pos = arm.get_gripper_position()
            if code == 0 and pos is not None:
                self._gripper = clamp_opening(pos / GRIPPER_OPEN)
        return Measured(positions=q, velocities=qd, efforts=efforts, gripper=self._gripper, state=state,
                        message=message)

    def close(self) -> None:
        if self._arm is not None:
            self._arm.set_state(state=STATE_STOPPED)  # stop servoing: the arm holds where it is
            self._arm.disconnect()
            self._arm = None

"""`--driver ur`: a Universal Robots arm through ur-rtde, streaming servoJ at the servo rate (125 Hz or more)."""

from __future__ import annotations

import math

import numpy as np

from .driver import DriverError, Measured

__all__ = ["URDriver", "JOINT_NAMES"]

JOINT_NAMES = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
               "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]  # as in ur_description
LOWER = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi])
UPPER = -LOWER
MAX_VELOCITY = math.pi  # rad/s: UR5/UR5e joint speed limit (180 deg/s)
SAFETY_NORMAL, SAFETY_REDUCED = 1, 2  # RTDE safety_mode values that allow motion
ROBOT_RUNNING = 7  # RTDE robot_mode


class URDriver:
    """servoJ(q, speed, acceleration, time = one period, lookahead_time, gain) every cycle; measured joints,
    speeds and torques from RTDE; estop / protective stop / safety faults from the safety mode."""

    name = "ur"

    def __init__(self, host: str, rate_hz: float = 500.0, lookahead_s: float = 0.1, gain: float = 300.0,
                 interfaces: tuple | None = None):
        if rate_hz < 125.0:
            raise DriverError(f"--servo-rate: servoJ must be streamed at 125 Hz or more, got {rate_hz:g}")
        if not 0.03 <= lookahead_s <= 0.2:
            raise DriverError(f"--lookahead: {lookahead_s:g} s outside ur-rtde's range 0.03..0.2")
        if not 100.0 <= gain <= 2000.0:
            raise DriverError(f"--gain: {gain:g} outside ur-rtde's range 100..2000")
        self.host = host
        self.joint_names = list(JOINT_NAMES)
        self.lower, self.upper = LOWER.copy(), UPPER.copy()
        self.max_velocity = np.full(6, MAX_VELOCITY)
        self.period_s = 1.0 / rate_hz
        self.lookahead_s, self.gain = lookahead_s, gain
        self._interfaces = interfaces  # (RTDEControlInterface, RTDEReceiveInterface); None = ur-rtde's
        self._ctrl = self._recv = None

    def open(self) -> Measured:
        if self._interfaces is None:
            try:
                from rtde_control import RTDEControlInterface
                from rtde_receive import RTDEReceiveInterface
            except ImportError as e:
                raise DriverError("the ur driver needs ur-rtde: pip install 'teleopd[ur]'") from e
            self._interfaces = (RTDEControlInterface, RTDEReceiveInterface)
        control, receive = self._interfaces
        rate = 1.0 / self.period_s
        try:
            self._recv = receive(self.host, rate)
            self._ctrl = control(self.host, rate)
        except RuntimeError as e:  # ur-rtde raises RuntimeError when the controller does not answer
            raise DriverError(f"ur: cannot connect to {self.host} ({e})") from e
        return self.read()

    def cycle(self, q: np.ndarray, qd: np.ndarray, gripper: float | None, dt: float) -> None:
        # speed and acceleration are unused by servoJ (the controller follows the point within `time`).
        self._ctrl.servoJ([float(x) for x in np.clip(q, self.lower, self.upper)], 0.0, 0.0, self.period_s,
                          self.lookahead_s, self.gain)

    def read(self) -> Measured:
        recv = self._recv
        q = np.array(recv.getActualQ(), dtype=float)
        qd = np.array(recv.getActualQd(), dtype=float)
        try:
            efforts = np.array(self._ctrl.getJointTorques(), dtype=float)  # PolyScope 5.x and later
            if efforts.shape != (6,):
                efforts = None
        except (RuntimeError, AttributeError):
            efforts = None
        state, message = "ok", ""
        if not recv.isConnected():
            state, message = "disconnected", f"RTDE connection to {self.host} lost"
        elif recv.isEmergencyStopped():
            state, message = "estop", "emergency stop"
        elif recv.isProtectiveStopped():
            state, message = "estop", "protective stop"
        elif recv.getSafetyMode() not in (SAFETY_NORMAL, SAFETY_REDUCED):
            state, message = "fault", f"safety mode {recv.getSafetyMode()}"
        elif recv.getRobotMode() != ROBOT_RUNNING:
            state, message = "fault", f"robot mode {recv.getRobotMode()} (not running)"
        return Measured(positions=q, velocities=qd, efforts=efforts, state=state, message=message)

    def close(self) -> None:
        if self._ctrl is not None:
            self._ctrl.servoStop()
            self._ctrl.stopScript()
            self._ctrl.disconnect()
        if self._recv is not None:
            self._recv.disconnect()
        self._ctrl = self._recv = None

"""What every robot driver offers the robot host: open, one control cycle, a measurement, close."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["Driver", "DriverError", "Measured", "clamp_opening"]


class DriverError(RuntimeError):
    """The driver cannot reach or control its arm; the message says why."""


@dataclass(frozen=True)
class Measured:
    """One measurement of the arm, in the driver's joint order (SI units: rad, rad/s, N m)."""

    positions: np.ndarray
    velocities: np.ndarray
    efforts: np.ndarray | None = None  # None where the driver cannot measure torques
    gripper: float | None = None  # opening, 0 closed .. 1 open; None without a gripper
    gripper_width_m: float | None = None
    state: str = "ok"  # ok | fault | estop | disconnected
    message: str = ""


class Driver(Protocol):
    """A robot arm behind its vendor SDK (or a simulation of one)."""

    name: str  # mujoco, piper, ur, xarm
    joint_names: list[str]  # the JointCommand names it executes, in its own order
    lower: np.ndarray  # joint limits the driver enforces, rad
    upper: np.ndarray
    max_velocity: np.ndarray  # fastest setpoint motion it accepts, rad/s
    period_s: float  # control period (servo rate)

    def open(self) -> Measured:
        """Connect, enable and enter streaming (servo) mode; the first measurement. Raises DriverError."""
        ...

    def cycle(self, q: np.ndarray, qd: np.ndarray, gripper: float | None, dt: float) -> None:
        """Send one setpoint (positions, velocities; gripper opening 0..1 or None = unchanged); dt since the last."""
        ...

    def read(self) -> Measured:
        """The newest measurement (never raises: a lost link is state `disconnected`)."""
        ...

    def close(self) -> None:
        """Stop streaming and leave the arm holding still."""
        ...


def clamp_opening(x: float) -> float:
    """A gripper opening limited to [0, 1]."""
    return min(1.0, max(0.0, float(x)))

"""Inverse kinematics: robot model loading (Pinocchio) and a warm-started damped least-squares solver."""

from teleopd.ik.model import Robot, RobotModelError
from teleopd.ik.solver import IKResult, Solver, orientation_goal

__all__ = ["IKResult", "Robot", "RobotModelError", "Solver", "orientation_goal"]

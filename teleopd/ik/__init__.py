"""Inverse kinematics: robot model loading (Pinocchio) and a warm-started damped least-squares solver.

    robot = Robot.load(urdf_path_or_None, "tool0")          # or Robot.from_config(binding.robot)
    solver = Solver(robot, binding.ik)
    result = solver.solve(target_xyz, q_warm)               # q_warm=None: cold start with restarts
    result.q, result.reachable, result.error_m              # q always within robot.lower/upper
    result = solver.solve(target_xyz, result.q, dt=1 / 30)  # tracking: no joint faster than its limit
    solver.reset(q_measured)                                # e.g. the robot's joint state on resuming
    result = solver.track(target_xyz)                       # warm from there, then from its own solutions
"""

from teleopd.ik.model import Robot, RobotModelError
from teleopd.ik.solver import IKResult, Solver, orientation_goal

__all__ = ["IKResult", "Robot", "RobotModelError", "Solver", "orientation_goal"]

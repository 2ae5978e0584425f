"""`teleopd robot`: run one robot host (a driver behind Zenoh) until SIGTERM/SIGINT."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time

import numpy as np
import zenoh

from .. import keys
from ..bus import add_zenoh_args, apply_zenoh_args, open_session
from ..config import ZenohConfig
from .driver import Driver, DriverError
from .host import RobotHost
from .setpoint import JointMap

__all__ = ["add_parser", "fetch_urdf", "make_driver"]

log = logging.getLogger("teleopd.robot")

DRIVERS = ("mujoco", "piper", "ur", "xarm")


def fetch_urdf(session: zenoh.Session, prefix: str, robot_id: str, timeout_s: float, stop: threading.Event) -> str:
    """The URDF the daemon serves for this robot (`<prefix>/robot/<id>/urdf`), waiting up to `timeout_s`."""
    key = keys.urdf(prefix, robot_id)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stop.is_set():
        for reply in session.get(key, timeout=1.0):
            if reply.ok is not None:
                return reply.ok.payload.to_string()
        stop.wait(0.2)
    raise DriverError(f"no URDF on {key} within {timeout_s:g} s (is the daemon running? or pass --urdf)")


def make_driver(args: argparse.Namespace, urdf_text: str | None = None) -> Driver:
    """The driver the command line asks for (SDKs are imported only here, per driver)."""
    if args.driver == "mujoco":
        from .mujoco_sim import MujocoDriver

        return MujocoDriver(urdf_text, ee_frame=args.ee_frame, timestep_s=args.timestep,
                            rate_hz=args.servo_rate or 250.0, kp=args.kp, kd=args.kd,
                            gravity_compensation=not args.no_gravity_compensation)
    if args.driver == "piper":
        from .piper import PiperDriver

        return PiperDriver(channel=args.can, interface=args.can_interface, rate_hz=args.servo_rate or 200.0,
                           speed_percent=args.speed, gripper_open_m=args.gripper_open_mm / 1000.0,
                           gripper_effort_nm=args.gripper_effort)
    if not args.host:
        raise DriverError(f"--driver {args.driver} needs --host (the controller's IP address)")
    if args.driver == "ur":
        from .ur import URDriver

        return URDriver(args.host, rate_hz=args.servo_rate or 500.0, lookahead_s=args.lookahead, gain=args.gain)
    from .xarm import XArmDriver

    return XArmDriver(args.host, dof=args.dof, rate_hz=args.servo_rate or 100.0, gripper=not args.no_gripper)


def cmd_robot(args: argparse.Namespace) -> int:
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    zcfg = apply_zenoh_args(ZenohConfig(), args)
    session = open_session(zcfg)
    host = None
    try:
        urdf_text = None
        if args.driver == "mujoco":
            if args.urdf:
                with open(args.urdf) as f:
                    urdf_text = f.read()
            else:
                urdf_text = fetch_urdf(session, zcfg.prefix, args.robot_id, args.urdf_timeout, stop)
        driver = make_driver(args, urdf_text)
        aliases = [n.strip() for n in args.joints.split(",")] if args.joints else None
        vmax = np.full(len(driver.joint_names), args.max_velocity) if args.max_velocity else None
        host = RobotHost(session, zcfg.prefix, args.robot_id, driver, JointMap(driver.joint_names, aliases),
                         rate_hz=args.rate, command_timeout_s=args.command_timeout, max_velocity=vmax)
        host.run(stop)
    except (DriverError, ValueError, OSError) as e:
        print(f"teleopd robot: {e}", file=sys.stderr)
        return 1
    finally:
        if host is not None:
            host.close()
        session.close()
    log.info("stopped")
    return 0


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def add_parser(sub) -> None:
    """Register `teleopd robot`."""
    p = sub.add_parser("robot", help="robot host: execute JointCommand/GripperCommand, publish RobotState")
    p.add_argument("--driver", required=True, choices=DRIVERS)
    p.add_argument("--robot-id", required=True, help="the robot id of the daemon's binding (e.g. arm0)")
    p.add_argument("--rate", type=_positive, default=50.0, help="RobotState rate, Hz (default 50)")
    p.add_argument("--servo-rate", type=_positive, help="control-loop rate, Hz (default: mujoco 250, piper 200, "
                                                         "ur 500, xarm 100)")
    p.add_argument("--command-timeout", type=_positive, default=0.5,
                   help="hold still when no JointCommand came for this long, s (default 0.5)")
    p.add_argument("--max-velocity", type=_positive, help="cap on setpoint speed, rad/s (default: the driver's)")
    p.add_argument("--joints", help="comma-separated JointCommand names of the driver's joints, in its order "
                                    "(default: the driver's own names)")
    sim = p.add_argument_group("mujoco")
    sim.add_argument("--urdf", help="URDF file (default: the daemon's, from <prefix>/robot/<id>/urdf)")
    sim.add_argument("--urdf-timeout", type=_positive, default=60.0, help="wait this long for the daemon's URDF, s")
    sim.add_argument("--ee-frame", default="tool0", help="end-effector frame: joints up to it are the arm")
    sim.add_argument("--timestep", type=_positive, default=0.002, help="physics step, s (default 0.002)")
    sim.add_argument("--kp", type=_positive, default=400.0, help="servo stiffness, N m/rad (default 400)")
    sim.add_argument("--kd", type=_positive, default=40.0, help="servo damping, N m s/rad (default 40)")
    sim.add_argument("--no-gravity-compensation", action="store_true", help="servos without gravity feed-forward")
    piper = p.add_argument_group("piper")
    piper.add_argument("--can", default="can0", help="CAN channel (default can0)")
    piper.add_argument("--can-interface", default="socketcan", help="python-can interface (socketcan, slcan, virtual)")
    piper.add_argument("--speed", type=int, default=100, help="MOVE J speed, percent (default 100)")
    piper.add_argument("--gripper-open-mm", type=_positive, default=70.0, help="gripper opening when open, mm")
    piper.add_argument("--gripper-effort", type=_positive, default=1.0, help="gripper force, N m (0..5)")
    net = p.add_argument_group("ur, xarm")
    net.add_argument("--host", help="the controller's IP address")
    net.add_argument("--lookahead", type=float, default=0.1, help="ur servoJ lookahead time, s (0.03..0.2)")
    net.add_argument("--gain", type=float, default=300.0, help="ur servoJ gain (100..2000)")
    net.add_argument("--dof", type=int, default=6, choices=[5, 6, 7], help="xarm joints (default 6)")
    net.add_argument("--no-gripper", action="store_true", help="xarm: no xArm gripper attached")
    add_zenoh_args(p)
    p.set_defaults(func=cmd_robot)

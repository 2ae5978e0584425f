"""The robot host: JointCommand and GripperCommand in, the driver's servo loop, RobotState out."""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import Counter

import numpy as np
import zenoh

from .. import keys, messages
from ..bus import DecodeCounters, Publisher, subscribe_decoded
from .driver import Driver, Measured
from .setpoint import CommandRejected, JointMap, Setpoints

__all__ = ["RobotHost", "state_message"]

log = logging.getLogger("teleopd.robot")

# A daemon holding for lack of feedback does not know where the arm is: its positions are no target.
BLIND_HOLDS = ("no_feedback", "feedback_timeout", "driver_fault", "driver_estop", "driver_disconnected")


def state_message(robot_id: str, seq: int, driver: str, names: list[str], m: Measured,
                  source: dict | None, gripper_command: str | None) -> dict:
    """The RobotState of one measurement."""
    msg = messages.make(
        "teleop.RobotState", robot_id=robot_id, seq=seq, stamp_ns=time.time_ns(), driver=driver, names=names,
        positions=[float(x) for x in m.positions], velocities=[float(x) for x in m.velocities],
        state=m.state, message=m.message[: messages.MAX_STR])
    if m.efforts is not None:
        msg["efforts"] = [float(x) for x in m.efforts]
    if m.gripper is not None:
        msg["gripper"] = {"position": float(m.gripper)}
        if gripper_command is not None:
            msg["gripper"]["command"] = gripper_command
        if m.gripper_width_m is not None:
            msg["gripper"]["width_m"] = float(m.gripper_width_m)
    if source is not None:
        msg["source"] = source
    return msg


class RobotHost:
    """Executes one robot's commands through its driver and publishes what the arm measures."""

    def __init__(self, session: zenoh.Session, prefix: str, robot_id: str, driver: Driver,
                 joint_map: JointMap | None = None, rate_hz: float = 50.0, command_timeout_s: float = 0.5,
                 max_velocity: np.ndarray | None = None):
        self.robot_id = robot_id
        self.driver = driver
        self.joint_map = joint_map or JointMap(driver.joint_names)
        self.publish_period_s = 1.0 / rate_hz
        vmax = driver.max_velocity if max_velocity is None else np.minimum(max_velocity, driver.max_velocity)
        self.setpoints = Setpoints(driver.lower, driver.upper, vmax, stale_s=command_timeout_s)
        self.counters = DecodeCounters()
        self.rejected: Counter[str] = Counter()
        self.executed = 0  # JointCommands taken into the servo loop
        self.published = 0
        self.cycles = 0
        self.late_cycles = 0  # cycles that started more than one period late
        self._lock = threading.Lock()
        self._pending: dict | None = None  # source of the newest accepted JointCommand
        self._source: dict | None = None  # ... of the one the servo loop last executed
        self._last: tuple[int, int] | None = None  # (seq, stamp_ns) of the newest accepted command
        self._gripper: float | None = None
        self._gripper_command: str | None = None
        self._session = session
        self._pub = Publisher(session, keys.robot_state(prefix, robot_id), "teleop.RobotState", command=True)
        self._subs = [
            subscribe_decoded(session, keys.joints(prefix, robot_id), "teleop.JointCommand", self.counters,
                              self._on_joints),
            subscribe_decoded(session, keys.gripper(prefix, robot_id), "teleop.GripperCommand", self.counters,
                              self._on_gripper),
        ]

    def _on_joints(self, msg: dict, recv_ns: int) -> None:
        """Zenoh's thread: a validated JointCommand."""
        try:
            if msg["robot_id"] != self.robot_id:
                raise CommandRejected("robot_id_mismatch", f"robot_id {msg['robot_id']!r} is not {self.robot_id!r}")
            if len(msg["positions"]) != len(msg["names"]) or len(msg["velocities"]) != len(msg["names"]):
                raise CommandRejected("length", "positions/velocities do not match names")
            idx = self.joint_map.order(msg["names"])
        except CommandRejected as e:
            self._reject(e)
            return
        seq, stamp = msg["seq"], msg["stamp_ns"]
        with self._lock:
            if self._last is not None and seq <= self._last[0] and stamp <= self._last[1]:
                self.rejected["stale"] += 1  # a duplicate or reordered command: never step back
                return
            self._last = (seq, stamp)
            if msg["state"] == "hold" and msg.get("reason") in BLIND_HOLDS:
                q, qd = self.setpoints.q, np.zeros_like(self.setpoints.q)  # stay where the arm is
            else:
                q, qd = np.asarray(msg["positions"])[idx], np.asarray(msg["velocities"])[idx]
            self.setpoints.command(q, qd, recv_ns / 1e9)
            self._pending = {"seq": seq, "stamp_ns": stamp, "state": msg["state"]}

    def _on_gripper(self, msg: dict, recv_ns: int) -> None:
        if msg["robot_id"] != self.robot_id:
            self._reject(CommandRejected("robot_id_mismatch", f"robot_id {msg['robot_id']!r} is not {self.robot_id!r}"))
            return
        with self._lock:
            self._gripper = 1.0 if msg["command"] == "open" else 0.0
            self._gripper_command = msg["command"]

    def _reject(self, e: CommandRejected) -> None:
        with self._lock:
            self.rejected[e.reason] += 1
            first = self.rejected[e.reason] == 1
        if first:
            log.warning("command rejected (%s): %s", e.reason, e)

    def run(self, stop: threading.Event) -> None:
        """The servo loop (this thread) until `stop` is set; the driver is opened here and closed at the end."""
        driver = self.driver
        measured = driver.open()
        with self._lock:
            self.setpoints.start(measured.positions)
        log.info("ready: robot_id=%s driver=%s joints=%s servo %.0f Hz, state %.0f Hz", self.robot_id,
                 driver.name, ",".join(self.joint_map.names), 1.0 / driver.period_s, 1.0 / self.publish_period_s)
        last = time.monotonic()
        next_publish = last
        seq = 0
        try:
            while not stop.is_set():
                now = time.monotonic()
                dt, last = now - last, now
                self.cycles += 1
                if dt > 2 * driver.period_s:
                    self.late_cycles += 1
                with self._lock:
                    if measured.state != "ok":
                        # Faulted or stopped: follow the arm, so it does not jump when it comes back.
                        self.setpoints.start(measured.positions)
                    q, qd = self.setpoints.next(now, dt)
                    stale = self.setpoints.stale(now)
                    if not stale and self._pending is not None:
                        if self._source is not self._pending:
                            self.executed += 1
                        self._source = self._pending
                    gripper, source, gripper_command = self._gripper, self._source, self._gripper_command
                driver.cycle(q, qd, gripper, dt)
                measured = driver.read()
                if now >= next_publish:
                    next_publish = max(next_publish + self.publish_period_s, now)
                    seq += 1
                    shown = measured
                    if stale and source is not None and measured.state == "ok" and not measured.message:
                        shown = dataclasses.replace(measured, message="holding: no recent JointCommand")
                    self._pub.put(state_message(self.robot_id, seq, driver.name, self.joint_map.names, shown,
                                                source, gripper_command))
                    self.published += 1
                stop.wait(max(0.0, last + driver.period_s - time.monotonic()))
        finally:
            driver.close()
            log.info("servo loop: %d cycles, %d late (over two periods); %d RobotStates; commands executed %d, "
                     "rejected %s", self.cycles, self.late_cycles, self.published, self.executed, dict(self.rejected))

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._pub.undeclare()

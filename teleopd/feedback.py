"""Closing the loop: the robot host's RobotState against the commands sent, and when the arm must hold.

The arm holds (JointCommand state `hold`, with `reason`) while, with `[bindings.robot] feedback = true`:
- no RobotState arrived yet (`no_feedback`), or none for longer than `feedback_timeout_ms` (`feedback_timeout`);
- the driver reports `fault`, `estop` or `disconnected` (`driver_fault`, ...: from that message on, no debounce);
- the tracking error, commanded − measured on any joint, exceeds `tracking_error_limit` (`tracking_error`).
The error compares the measurement with the command the robot host says it executed (RobotState `source`),
so network delay does not count as error; only the servo's own lag and real deviations do.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

import numpy as np

from .config import RobotConfig

__all__ = ["BLIND", "FeedbackMonitor", "HISTORY", "from_joint_state", "subscribe_joint_states"]

HISTORY = 256  # commands remembered for matching RobotState.source (8.5 s at 30 Hz)
# Holds during which the daemon does not know where the arm is: the commands sent meanwhile are no
# reference for the tracking error, so recovering from them needs fresh, ok feedback only.
BLIND = ("no_feedback", "feedback_timeout", "driver_fault", "driver_estop", "driver_disconnected")


class FeedbackMonitor:
    """Latest measured state of one robot, matched against the commands sent to it (thread-safe)."""

    def __init__(self, joint_names: list[str], cfg: RobotConfig):
        self.names = list(joint_names)
        self.enabled = cfg.feedback
        self.timeout_s = cfg.feedback_timeout_ms / 1e3
        self.limit = cfg.tracking_error_limit
        self._lock = threading.Lock()
        self._sent: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._latest_sent: np.ndarray | None = None
        self._state: dict | None = None
        self._recv_s: float | None = None
        self._measured: np.ndarray | None = None  # command order
        self._error: np.ndarray | None = None
        self._since_seq = -1  # commands up to this seq are not judged (sent before a restart from measured)
        self._last_seq = -1
        self.received = 0
        self.unusable = 0  # RobotStates that do not cover the commanded joints
        self.holds = 0  # times a hold started because of feedback
        self.reason = ""  # current hold reason ("" = none)

    def sent(self, seq: int, stamp_ns: int, q: np.ndarray) -> None:
        """A JointCommand just published (command order)."""
        q = np.asarray(q, dtype=float)
        with self._lock:
            self._sent[(seq, stamp_ns)] = q
            self._latest_sent = q
            self._last_seq = seq
            while len(self._sent) > HISTORY:
                self._sent.popitem(last=False)

    def offer(self, msg: dict, recv_ns: int | None = None) -> None:
        """A validated RobotState (any thread)."""
        where = {n: i for i, n in enumerate(msg["names"])}
        with self._lock:
            self.received += 1
            if any(n not in where for n in self.names):
                self.unusable += 1
                return
            q = np.array([msg["positions"][where[n]] for n in self.names])
            source = msg.get("source")
            commanded = self._sent.get((source["seq"], source["stamp_ns"])) if source else None
            if commanded is None:
                commanded = self._latest_sent
            if source is None or source["seq"] <= self._since_seq:
                commanded = None
            self._state, self._measured = msg, q
            self._error = None if commanded is None else commanded - q
            self._recv_s = (recv_ns / 1e9) if recv_ns is not None else time.monotonic()

    def restart(self) -> None:
        """The commands start again from the measured joints: judge only the ones sent from now on."""
        with self._lock:
            self._since_seq, self._error = self._last_seq, None

    def check(self, now_s: float) -> str:
        """Why the arm must hold now ("" when it need not); counts each hold that starts."""
        reason = self._reason(now_s) if self.enabled else ""
        if reason == "tracking_error" and self.reason in BLIND:
            reason = ""  # back from a blind hold: resume from the measured joints whatever was commanded meanwhile
        if reason and not self.reason:
            self.holds += 1
        self.reason = reason
        return reason

    def _reason(self, now_s: float) -> str:
        with self._lock:
            if self._state is None:
                return "no_feedback"
            if now_s - self._recv_s > self.timeout_s:
                return "feedback_timeout"
            if self._state["state"] != "ok":
                return f"driver_{self._state['state']}"
            if self._error is not None and float(np.max(np.abs(self._error))) > self.limit:
                return "tracking_error"
        return ""

    def measured(self) -> np.ndarray | None:
        """The newest measured positions in command order, or None before any."""
        with self._lock:
            return None if self._measured is None else self._measured.copy()

    def status(self, now_s: float) -> dict:
        """The Status entry: feedback age, tracking error per joint, driver state, hold reason."""
        with self._lock:
            state, error = self._state, self._error
            age_ms = None if self._recv_s is None else round((now_s - self._recv_s) * 1e3, 1)
        out = {"enabled": self.enabled, "received": self.received, "age_ms": age_ms,
               "hold_reason": self.reason, "holds": self.holds, "unusable": self.unusable}
        if state is not None:
            out.update(driver=state["driver"], driver_state=state["state"], message=state["message"],
                       source_seq=state.get("source", {}).get("seq"))
        if error is not None:
            out["tracking_error"] = {n: round(float(e), 5) for n, e in zip(self.names, error)}
            out["tracking_error_max"] = round(float(np.max(np.abs(error))), 5)
        return out


def from_joint_state(robot_id: str, js: dict) -> dict:
    """A RobotState from a decoded ROS 2 sensor_msgs/JointState (teleopd.ros2.messages.decode_joint_state).

    A JointState carries no driver state and no executed command: it counts as `ok`, and its tracking
    error is taken against the newest command sent (network delay included).
    """
    msg = {"schema": "teleop.RobotState", "v": 1, "robot_id": robot_id, "seq": 0, "stamp_ns": js["stamp_ns"],
           "driver": "ros2", "names": js["names"], "positions": js["positions"],
           "velocities": js["velocities"] or [0.0] * len(js["names"]), "state": "ok", "message": ""}
    if js["efforts"]:
        msg["efforts"] = js["efforts"]
    return msg


def subscribe_joint_states(session, ros2, robot_id: str, monitor: FeedbackMonitor, counters):
    """Measured state as ROS 2 JointState on /<namespace>/<robot_id>/joint_states ([ros2] enabled)."""
    from .messages import MessageError
    from .ros2.messages import RosMessageError, decode_joint_state
    from .ros2.names import joint_states_keyexpr

    def on_sample(sample) -> None:
        try:
            js = decode_joint_state(sample.payload.to_bytes())
        except RosMessageError as e:
            counters.count(str(sample.key_expr), MessageError("ros2", str(e)))
            return
        monitor.offer(from_joint_state(robot_id, js), time.monotonic_ns())

    key = joint_states_keyexpr(ros2.domain_id, ros2.namespace, robot_id, ros2.mode)
    return session.declare_subscriber(key, on_sample)

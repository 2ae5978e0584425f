"""Arm stage: invariant mapping → IK → motion limits → JointCommand and GripperCommand."""

from __future__ import annotations

import time
from collections import Counter
from typing import Callable

import numpy as np

from .. import messages
from ..config import BindingConfig
from ..feedback import FeedbackMonitor
from ..ik.model import Robot
from ..ik.solver import IKResult, Solver
from ..mapping import DegenerateSkeleton, hand_goal
from ..pipeline import Frame
from ..safety import MotionCommand, MotionLimiter


class ArmStage:
    """Follows the controlling hand with the arm; holds, pauses and resumes without a jump."""

    name = "arm"

    def __init__(self, binding: BindingConfig):
        self.binding = binding
        self.robot = Robot.from_config(binding.robot)
        self.solver = Solver(self.robot, binding.ik)
        self.solver.defer_search = True  # (its search for another solution runs in `background`, after the put)
        self.limiter = MotionLimiter(self.robot, binding.safety)
        self.side = binding.hand.side
        self.mode = binding.mapping.mode
        self.paused = False
        self.seq = 0
        self.source = {"sensor_id": binding.sensor_id, "seq": 0, "stamp_ns": 0}
        self.target = self.robot.fk(self.limiter.q)[0]
        self.ik: IKResult | None = None
        self.engaged = False  # IK warm-starts from its own last solution only while tracking continuously
        self.gripper = "open"  # the filtered hand state, set by GripperStage; kept while nobody is tracked
        self.p_closed = 0.0
        self._stamp_ns = 0
        self._state = self.limiter.state
        self._last_command = (self.seq, self._stamp_ns, self.source, self._state)  # of the last JointCommand
        self.body_id = -1
        self.rejected: Counter[str] = Counter()  # skeletons the mapping refused, by reason
        self._min_period_s = 1.0 / binding.safety.publish_rate_hz
        self._last_publish_s = -np.inf
        self._stamp_s: float | None = None  # last frame's stamp, and the local time it was processed
        self._stamp_local_s = 0.0
        self.feedback = FeedbackMonitor(self.robot.joint_names, binding.robot)
        self._held = ""  # the feedback hold in force ("" = none)
        self._frame_done_s = 0.0  # local time of the last frame this stage completed (a failed one is stale input)

    def _clock(self, frame: Frame | None, now_s: float) -> float:
        """Motion time in seconds: the sensor's stamps on frames, extrapolated by the local clock between them.

        Frame-to-frame dt then comes from the capture times, so a replayed recording yields the same
        commands as the live session, and network jitter does not shake the velocity limiting.
        """
        if frame is not None:
            self._stamp_s, self._stamp_local_s = frame.stamp_ns / 1e9, now_s
        if self._stamp_s is None:
            return now_s
        return self._stamp_s + (now_s - self._stamp_local_s)

    def _feedback_hold(self, now_s: float) -> str:
        """The feedback hold reason now; on recovery, restart the limiter and IK from the measured joints."""
        reason = self.feedback.check(now_s)
        if not reason and self._held:
            measured = self.feedback.measured()
            if measured is not None:
                self.limiter.reset(measured)
                self.feedback.restart()
                self.engaged = False  # the next solve warm-starts from limiter.q: the measured joints
        self._held = reason
        return reason

    def run(self, frame: Frame) -> None:
        t = self._clock(frame, frame.now_s)
        self.source = {"sensor_id": frame.sensor_id, "seq": frame.seq, "stamp_ns": frame.stamp_ns}
        body_id = frame.operator_held if frame.body_id is None else frame.body_id
        self.body_id = -1 if body_id is None else body_id
        if self._feedback_hold(frame.now_s):
            self.engaged = False
            cmd = self.limiter.step(t, state_hint="hold")
        elif frame.operator_held is not None:
            cmd = self.limiter.step(t)  # as a missing frame: on to the last goal, hold once the input is stale
        elif frame.body_id is None:
            self.engaged = False
            cmd = self.limiter.step(t, state_hint="no_user")
        else:
            joints = frame.bodies[frame.body_id]
            try:
                self.target = hand_goal(joints, self.binding.mapping, self.side, self.mode)
            except DegenerateSkeleton as e:
                # Nothing of this frame reaches IK; the limiter keeps braking/holding as on a missing frame.
                self.rejected[e.reason] += 1
                cmd = self.limiter.step(t)
            else:
                if self.paused:
                    self.engaged = False
                    cmd = self.limiter.step(t, state_hint="paused")
                else:
                    q_goal = self._solve()
                    cmd = self.limiter.step(t, q_goal, "tracking", hand=joints[f"hand_{self.side}"])
                    self.engaged = cmd.state == "tracking"
        frame.outputs.append(self._joint_command(cmd, frame.now_s))
        frame.results["command"] = self._last_command  # this frame's JointCommand, for its GripperCommand
        self._frame_done_s = frame.now_s

    def idle(self, now_s: float) -> list[tuple[str, dict]]:
        """Input stale past hold_after_ms: keep publishing at the frame rate so drivers see `hold`, not silence."""
        if now_s - self._last_publish_s < self._min_period_s:
            return []
        if self._stamp_s is None:  # no frame yet: the arm rests where it is, the limiter's clock not started
            state = "hold" if self._feedback_hold(now_s) else self.limiter.state
            rest = MotionCommand(self.limiter.q.copy(), np.zeros_like(self.limiter.q), state)
            return [self._joint_command(rest, now_s), self.gripper_command()]
        if (now_s - self._frame_done_s) * 1e3 <= self.binding.safety.hold_after_ms:
            # A late frame is not yet stale input: leave the limiter alone, so the commands depend on
            # the frames alone (a replay reproduces them whatever the scheduling jitter).
            return []
        self._feedback_hold(now_s)
        cmd = self.limiter.step(self._clock(None, now_s))
        self.engaged = False
        return [self._joint_command(cmd, now_s), self.gripper_command()]

    def _solve(self) -> np.ndarray:
        # Warm from the last solution while tracking; on (re-)engaging, from where the arm is now, so
        # the nearest solution is chosen; restarts only if that does not converge.
        warm = self.ik.q if (self.engaged and self.ik is not None) else self.limiter.q
        result = self.solver.solve(self.target, warm)
        if not result.reachable and not self.engaged:
            cold = self.solver.solve(self.target, None)
            if cold.reachable:
                result = cold
        self.ik = result
        return result.q

    def background(self) -> None:
        """Work left off the command path, for after this frame's JointCommand is out: the IK's share of a search for
        another solution (up to ~1 ms while tracking is stuck, e.g. on a goal beyond reach)."""
        self.solver.search()

    def apply(self, action: str) -> None:
        """A gesture's bound action; it shows in the JointCommands made from now on. None of them moves the arm."""
        if action == "pause":
            self.paused = True
        elif action == "resume":
            self.paused = False
        elif action == "toggle_mode":
            self.mode = "mirror" if self.mode == "direct" else "direct"

    def _joint_command(self, cmd: MotionCommand, now_s: float) -> tuple[str, dict]:
        self.seq += 1
        self._last_publish_s = now_s
        self._stamp_ns = time.time_ns()
        self._state = cmd.state
        self._last_command = (self.seq, self._stamp_ns, self.source, cmd.state)
        joints = messages.make(
            "teleop.JointCommand", robot_id=self.binding.robot_id, seq=self.seq, stamp_ns=self._stamp_ns,
            source=self.source,
            names=self.robot.joint_names, positions=cmd.q.tolist(), velocities=cmd.qd.tolist(),
            target=self.target.tolist(), reachable=bool(self.ik.reachable) if self.ik else False,
            ik_error_m=float(self.ik.error_m) if self.ik else 0.0, mode=self.mode, state=cmd.state,
            body_id=self.body_id)
        if cmd.state == "hold":
            joints["reason"] = self._held or "stale_input"
        self.feedback.sent(self.seq, self._stamp_ns, cmd.q)
        return ("joints", joints)

    def gripper_command(self, command: tuple | None = None) -> tuple[str, dict]:
        """The GripperCommand beside a JointCommand (same seq, source and state): by default the last one."""
        # One snapshot: the recognition worker calls this while the loop may be making the next JointCommand.
        seq, stamp_ns, source, state = command or self._last_command
        return ("gripper", messages.make(
            "teleop.GripperCommand", robot_id=self.binding.robot_id, seq=seq, stamp_ns=stamp_ns,
            source=source, command=self.gripper, p_closed=float(self.p_closed), state=state))

    def queryables(self) -> list[tuple[str, Callable[[], tuple[bytes, str]]]]:
        """The URDF for dashboards: <prefix>/robot/<robot_id>/urdf -> (payload, encoding)."""
        text = self.robot.urdf_text.encode()
        return [(f"robot/{self.binding.robot_id}/urdf", lambda: (text, "text/xml"))]

    def carry_over(self, old: "ArmStage") -> None:
        """After a restart with fresh stage state: keep the commanded motion, its clock, the command seq and the
        user's pause and mode, so the robot sees neither a jump nor a seq reset nor an unasked resume. The
        feedback monitor carries over too: the robot's measured state is not stage state, and its subscriptions
        keep feeding the same monitor."""
        self.limiter, self.seq, self.paused, self.mode = old.limiter, old.seq, old.paused, old.mode
        self._stamp_s, self._stamp_local_s, self._frame_done_s = old._stamp_s, old._stamp_local_s, old._frame_done_s
        self.feedback, self._held, self._last_command = old.feedback, old._held, old._last_command

    def subscriptions(self) -> list[tuple[str, str, object]]:
        """The robot host's measured state feeds the feedback monitor: (key, schema, deliver)."""
        return [(f"robot/{self.binding.robot_id}/state", "teleop.RobotState", self.feedback.offer)]

    def status(self) -> dict:
        return {"state": self.limiter.state, "mode": self.mode, "paused": self.paused,
                "hand_glitches": self.limiter.glitches, "skeletons_rejected": dict(self.rejected),
                "ik_reachable": bool(self.ik.reachable) if self.ik else None,
                "feedback": self.feedback.status(time.monotonic())}


class GripperStage:
    """After the hand stage: the GripperCommand of this frame follows its filtered hand state."""

    name = "gripper"

    def __init__(self, arm: ArmStage):
        self.arm = arm

    def run(self, frame: Frame) -> None:
        hand = frame.results.get("hand")
        if hand is not None:
            self.arm.gripper, self.arm.p_closed = hand.filtered, hand.p_closed
        frame.outputs.append(self.arm.gripper_command(frame.results.get("command")))

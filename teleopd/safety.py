"""Motion safety: velocity/acceleration-limited joint commands, glitch rejection, stale-input states.

States (the JointCommand `state`):
- tracking: a tracked user's goal is followed at once (no engagement step);
- no_user: no tracked body; the arm brakes within its acceleration limits and keeps its position;
- paused: by command (gestures); same as no_user;
- hold: no usable goal for longer than `hold_after_ms`, or by the robot's feedback (hint "hold",
  teleopd/feedback.py); brake, keep the last positions, zero velocity.
Whatever the state, the output moves from where it is at bounded velocity and acceleration, so leaving
hold, pause or no_user ramps smoothly from the held posture: it never jumps.

Body selection (`select_body`): keep the engaged body while the sensor still tracks it; otherwise
take the tracked body closest to the sensor (its shoulder_center nearest the camera origin), the lower
body_id on a tie; none when nobody is tracked.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from teleopd.config import SafetyConfig
from teleopd.ik.model import Robot

MAX_DT_S = 0.1  # a longer gap between steps (a stalled loop, a clock jump) is treated as this long
MIN_DT_S = 1e-4  # steps closer than this are the same instant
GLITCH_CONFIRM_FRAMES = 3  # a jumped hand that stays put this many frames is a real move, not a glitch


@dataclass(frozen=True)
class MotionCommand:
    """One limited command: positions within the joint limits, velocities within the velocity limits."""

    q: np.ndarray
    qd: np.ndarray
    state: str


def select_body(bodies: Iterable[Mapping[str, Any]], engaged_id: int | None) -> int | None:
    """The body to follow: the engaged one while tracked, else the tracked body closest to the sensor."""
    best: tuple[float, int] | None = None
    for body in bodies:
        body_id = int(body["body_id"])
        if body_id == engaged_id:
            return body_id
        center = np.asarray(body["joints"].get("shoulder_center", (math.nan,) * 3), dtype=float)
        distance = float(np.linalg.norm(center)) if np.all(np.isfinite(center)) else math.inf
        if best is None or (distance, body_id) < best:
            best = (distance, body_id)
    return None if best is None else best[1]


class MotionLimiter:
    """Turns IK goals into safe joint commands; call `step` on every frame and on every idle tick."""

    def __init__(self, robot: Robot, cfg: SafetyConfig | None = None, q_start: np.ndarray | None = None):
        cfg = cfg or SafetyConfig()
        self.cfg = cfg
        self.names = list(robot.joint_names)
        unknown = sorted((set(cfg.max_velocity) | set(cfg.acceleration)) - set(self.names))
        if unknown:
            raise ValueError(f"safety: unknown joint {unknown[0]!r} (joints: {', '.join(self.names)})")
        self.lower = robot.lower.copy()
        self.upper = robot.upper.copy()
        self.max_velocity = np.array(
            [cfg.max_velocity.get(n, v * cfg.velocity_scale) for n, v in zip(self.names, robot.velocity)]
        )
        self.max_acceleration = np.array([cfg.acceleration.get(n, cfg.max_acceleration) for n in self.names])
        if np.any(self.max_velocity <= 0) or np.any(self.max_acceleration <= 0):
            raise ValueError("safety: velocity and acceleration limits must be > 0")
        if cfg.smoothing_frames < 0:
            raise ValueError("safety.smoothing_frames: must be >= 0")
        # EMA goal filter with weight alpha lags a constant-speed goal by (1 - alpha)/alpha frames.
        self.alpha = 1.0 / (1.0 + cfg.smoothing_frames)
        q0 = robot.neutral if q_start is None else np.asarray(q_start, dtype=float)
        self.q = self._clamp(np.nan_to_num(q0))
        self.qd = np.zeros_like(self.q)
        self.goal = self.q.copy()  # filtered goal being tracked
        self.state = "no_user"
        self._mode = "no_user"  # last state hint
        self._last_step_s: float | None = None
        self._last_goal_s = -math.inf
        self._goal_velocity = np.zeros_like(self.q)
        self._hand: np.ndarray | None = None  # last accepted hand position
        self._jumped: np.ndarray | None = None  # where a rejected hand jumped to
        self._jumped_frames = 0
        self.glitches = 0  # rejected hand jumps, for the status counters

    def reset(self, q: np.ndarray) -> None:
        """Start again from measured positions `q` at rest (e.g. a robot driver's joint state)."""
        self.q = self._clamp(np.nan_to_num(np.asarray(q, dtype=float)))
        self.qd = np.zeros_like(self.q)
        self.goal = self.q.copy()
        self._goal_velocity[:] = 0.0
        self._hand = None

    def step(
        self,
        now_s: float,
        q_goal: np.ndarray | None = None,
        state_hint: str | None = None,
        hand: np.ndarray | None = None,
    ) -> MotionCommand:
        """Advance to `now_s` (seconds, monotonic).

        On a frame pass its state hint ("tracking" with the IK goal and the controlling hand's position,
        "no_user", "paused" or "hold"); between frames pass nothing. Goals with NaN, and hands that jumped further
        than max_hand_jump_m since the last frame, are ignored.
        """
        if state_hint is not None:
            if state_hint not in ("tracking", "no_user", "paused", "hold"):
                raise ValueError(f"state_hint must be tracking, no_user, paused or hold, got {state_hint!r}")
            if state_hint != "tracking":
                self._hand = None  # the next user, or the same one later, starts afresh
            self._mode = state_hint
        dt = self._dt(now_s)
        engaged = self.state == "tracking"
        if self._mode == "tracking" and q_goal is not None and self._accept(q_goal, hand):
            self._last_goal_s = now_s
            self._update_goal(np.asarray(q_goal, dtype=float), dt, fresh=not engaged)
        else:
            self._goal_velocity[:] = 0.0
        stale = (now_s - self._last_goal_s) * 1000.0 > self.cfg.hold_after_ms
        if self._mode in ("paused", "hold"):
            self.state = self._mode
        elif self._mode == "tracking" and not stale:
            self.state = "tracking"
        elif self._mode == "tracking":
            self.state = "hold"
        else:
            self.state = "no_user"
        if self.state != "tracking" and engaged:
            # Leaving tracking: brake towards where the arm can stop, then keep that posture.
            self.goal = self._clamp(self.q + self.qd * np.abs(self.qd) / (2.0 * self.max_acceleration))
        self._advance(dt)
        return MotionCommand(self.q.copy(), self.qd.copy(), self.state)

    def _dt(self, now_s: float) -> float:
        last, self._last_step_s = self._last_step_s, now_s
        if last is None:
            return 0.0
        return min(max(now_s - last, 0.0), MAX_DT_S)

    def _accept(self, q_goal: np.ndarray, hand: np.ndarray | None) -> bool:
        if not _finite(q_goal):
            return False
        if hand is None:
            return True
        hand = np.asarray(hand, dtype=float)
        if not _finite(hand):
            return False
        if self._hand is None or _norm(hand - self._hand) <= self.cfg.max_hand_jump_m:
            self._hand, self._jumped, self._jumped_frames = hand, None, 0
            return True
        # A jump: hold unless the hand stays at its new place for a few frames (then it really moved).
        self.glitches += 1
        if self._jumped is not None and _norm(hand - self._jumped) <= self.cfg.max_hand_jump_m:
            self._jumped_frames += 1
        else:
            self._jumped_frames = 1
        self._jumped = hand
        if self._jumped_frames >= GLITCH_CONFIRM_FRAMES:
            self._hand, self._jumped, self._jumped_frames = hand, None, 0
            return True
        return False

    def _update_goal(self, q_goal: np.ndarray, dt: float, fresh: bool) -> None:
        if fresh:
            # (Re-)engaging: no filter history, no goal velocity; the limiter ramps from rest.
            self.goal = self._clamp(q_goal)
            self._goal_velocity[:] = 0.0
            return
        # (Python floats, as in _advance: the clamp, then the EMA step and its velocity)
        goal, velocity = [], []
        for target, previous, lower, upper in zip(q_goal.tolist(), self.goal.tolist(), self.lower.tolist(),
                                                  self.upper.tolist()):
            x = previous + self.alpha * (_min(_max(target, lower), upper) - previous)
            goal.append(x)
            velocity.append((x - previous) / dt if dt > 0 else 0.0)
        self.goal, self._goal_velocity = np.array(goal), np.array(velocity)

    def _advance(self, dt: float) -> None:
        if dt < MIN_DT_S:
            return  # the same instant: nothing moves (dividing by a tiny dt would only amplify roundoff)
        # Joint by joint in Python floats: this runs on every frame before its JointCommand, and on 6-7 joints it
        # costs a fraction of the ~60 small-array numpy calls it replaces, with the same operations in the same
        # order (so the same numbers; _min/_max break ties and pass NaN on as numpy.minimum/maximum do).
        q_next, qd_next = [], []
        for q, qd, goal, goal_v, a, vmax, lower, upper in zip(
            self.q.tolist(), self.qd.tolist(), self.goal.tolist(), self._goal_velocity.tolist(),
            self.max_acceleration.tolist(), self.max_velocity.tolist(), self.lower.tolist(), self.upper.tolist(),
        ):
            a_dt = a * dt
            # Track the goal's own motion plus a closing speed that can still stop at the goal:
            # no lag at constant goal speed, no overshoot when the goal stops.
            error = goal - q - goal_v * dt
            distance = abs(error)
            closing = _sign(error) * _min(distance / dt, _stoppable(distance, a, a_dt))
            v = _min(_max(goal_v + closing, -vmax), vmax)
            v = _min(_max(v, qd - a_dt), qd + a_dt)
            # Never faster towards a joint limit than lets the joint stop before it (a goal moving into
            # the limit would otherwise be followed into it, and the clamp would brake beyond `a`).
            v = _min(_max(v, -_stoppable(q - lower, a, a_dt)), _stoppable(upper - q, a, a_dt))
            q_new = _min(_max(q + v * dt, lower), upper)
            q_next.append(q_new)
            qd_next.append(_min(_max((q_new - q) / dt, -vmax), vmax))  # (the clip only removes float roundoff)
        if all(map(math.isfinite, q_next)) and all(map(math.isfinite, qd_next)):
            self.q, self.qd = np.array(q_next), np.array(qd_next)
        else:  # pragma: no cover - defensive
            self.qd = np.zeros_like(self.q)
        if self.state != "tracking" and (np.abs(self.q - self.goal) < 1e-9).all() and (np.abs(self.qd) < 1e-9).all():
            self.qd = np.zeros_like(self.qd)

    def _clamp(self, q: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(q, self.lower), self.upper)


def _stoppable(distance: float, a: float, a_dt: float) -> float:
    """Largest speed at which moving one step of dt (a_dt = a dt) still leaves room to stop within `distance`.

    v dt + v^2 / (2a) <= d: the discrete-time braking bound (the continuous sqrt(2 a d) overshoots
    by up to v dt at long frames).
    """
    return math.sqrt(a_dt * a_dt + 2.0 * a * _max(distance, 0.0)) - a_dt


def _finite(x: np.ndarray) -> bool:
    """np.isfinite(x).all() of a small array, without its two numpy calls."""
    return all(map(math.isfinite, np.asarray(x, dtype=float).ravel().tolist()))


def _norm(x: np.ndarray) -> float:
    """np.linalg.norm of a vector (which is sqrt(x . x) too), without its overhead."""
    return math.sqrt(x.dot(x))


def _min(a: float, b: float) -> float:
    """numpy.minimum of two floats: NaN if either is; of equals, b (so the sign of a zero comes out the same)."""
    return a if a < b or a != a else b


def _max(a: float, b: float) -> float:
    """numpy.maximum of two floats: NaN if either is; of equals, b."""
    return a if a > b or a != a else b


def _sign(x: float) -> float:
    """numpy.sign of a float (NaN stays NaN)."""
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0 if x == 0.0 else x

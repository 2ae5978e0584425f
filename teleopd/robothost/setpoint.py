"""From 30 Hz JointCommands to a servo-rate setpoint: name mapping, first-order hold, the host's own limits."""

from __future__ import annotations

import numpy as np

__all__ = ["JointMap", "Setpoints", "CommandRejected"]


class CommandRejected(ValueError):
    """A JointCommand this robot must not execute; `reason` is its counter name."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class JointMap:
    """Which JointCommand entry drives which driver joint (by name; `aliases` renames the driver's joints)."""

    def __init__(self, driver_names: list[str], aliases: list[str] | None = None):
        if aliases and len(aliases) != len(driver_names):
            raise ValueError(f"--joints: {len(aliases)} names for {len(driver_names)} driver joints "
                             f"({', '.join(driver_names)})")
        self.names = list(aliases or driver_names)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._cache: tuple[tuple[str, ...], np.ndarray] | None = None

    def order(self, names: list[str]) -> np.ndarray:
        """For each driver joint, its index in a command with these names; raises CommandRejected."""
        key = tuple(names)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        where = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.names if n not in where]
        if missing or len(where) != len(names):
            raise CommandRejected("names", f"JointCommand names {list(names)} do not cover this robot's joints "
                                           f"{self.names} (missing {missing or 'none'}; use --joints to map them)")
        idx = np.array([where[n] for n in self.names])
        self._cache = (key, idx)
        return idx


class Setpoints:
    """The setpoint of each control cycle: the newest command, extrapolated by its velocity, held when stale.

    The driver's own limits apply on top of the daemon's: positions clamped to the joint range, and the
    setpoint never moves faster than `max_velocity`, so a first command far from where the arm stands
    (or a daemon that restarts elsewhere) is approached at that speed instead of jumped to.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, max_velocity: np.ndarray,
                 extrapolate_s: float = 0.05, stale_s: float = 0.5):
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.max_velocity = np.asarray(max_velocity, float)
        self.extrapolate_s = extrapolate_s
        self.stale_s = stale_s
        self.q = np.zeros_like(self.lower)
        self.qd = np.zeros_like(self.lower)
        self._cmd: tuple[np.ndarray, np.ndarray, float] | None = None

    def start(self, q: np.ndarray) -> None:
        """(Re)start from measured positions at rest, forgetting any command."""
        self.q = np.clip(np.asarray(q, float), self.lower, self.upper)
        self.qd = np.zeros_like(self.q)
        self._cmd = None

    def command(self, q: np.ndarray, qd: np.ndarray, now_s: float) -> None:
        """A new command (driver order) received at monotonic time `now_s`."""
        self._cmd = (np.asarray(q, float), np.asarray(qd, float), now_s)

    def stale(self, now_s: float) -> bool:
        """No command, or none for longer than `stale_s`."""
        return self._cmd is None or now_s - self._cmd[2] > self.stale_s

    def next(self, now_s: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The setpoint for the cycle at `now_s`, `dt` after the previous one."""
        if self.stale(now_s):
            target = self.q
        else:
            q, qd, t = self._cmd
            target = q + qd * min(now_s - t, self.extrapolate_s)
        target = np.clip(target, self.lower, self.upper)
        if dt <= 0:
            return self.q.copy(), np.zeros_like(self.q)
        step = np.clip(target - self.q, -self.max_velocity * dt, self.max_velocity * dt)
        self.q = self.q + step
        self.qd = step / dt
        return self.q.copy(), self.qd.copy()

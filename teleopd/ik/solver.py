"""Warm-started damped least-squares IK that stays on the user's branch, with box-constrained joints.

Each iteration solves (J J^T + lambda I) x = e - J p and steps dq = J^T x + p: the damped least-squares step
on the task (position, or position and weighted orientation); lambda grows with the (clamped) error, the step
is bounded, and joints that would leave their range (or, with `dt`, move faster than their velocity limit)
are frozen at the bound while the others re-solve.

Tracking (a warm solve from the solver's own last solution) carries the last motion on as its first guess
(predictor-corrector), so a path through a singularity leaves it on the branch it was moving along instead of
bouncing back onto the mirrored one. A tracking solve first takes up to QUICK_STEPS of the same steps without the
descent's bookkeeping (`_quick`; position goals in Python floats, their first step aimed off by the residual the
last frame's first step left; 6D goals' errors in Python floats), which is all most frames of a smooth path
need. On redundant tasks (7-DOF 6D, 6-DOF position-only) the null space is used only to keep joints away from
their limits (weighted least norm plus a push p that vanishes mid-range), never to pull toward a fixed posture,
so a goal that holds still leaves the arm still.
A warm solve (with `dt`) that misses the goal retries from random postures within the frame's reach. When
tracking is stuck all the same, by more than SWITCH_AFTER_M (typically a joint at its limit on a posture from
which the goal continues only through it), the solution nearest in time at the velocity limits is looked for
among the cold-start seeds (`branch_switch`; a few seeds a frame, so that no solve pays for the whole search),
and the arm moves over to it along a straight joint-space line at the velocity limits (with `dt`; without, the
solve returns it and the caller's limiter paces the move). That solution follows the goal meanwhile; tracking
resumes on arrival, or once a solution lies within reach. A search that finds nothing waits longer each time
while the goal stays where it failed; a frame within reach neither drops a search under way nor ends the wait (a
goal at the edge of the workspace is in and out of reach from frame to frame). A descent gives up once a few
iterations have not cut its error by a tenth (`STALL2`): a goal just beyond reach is not crept toward for the whole
iteration budget.
Cold solves try the neutral posture, the nearest poses of a precomputed library, then random restarts.
A Solver keeps Pinocchio data and tracking state and is not thread-safe: one per robot binding.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from teleopd.config import IKConfig
from teleopd.ik.model import Robot


def _lapack_dposv():
    """LAPACK's SPD solver from scipy's f2py module, loaded alone: ~3 us a call where numpy.linalg.solve takes
    ~30 us, without `import scipy.linalg` (~1.4 s and ~30 MiB of start-up for this one function)."""
    try:
        spec = importlib.util.find_spec("scipy")  # finds the package without running its __init__
        library = next((Path(spec.origin).parent / "linalg").glob("_flapack.*")) if spec and spec.origin else None
    except StopIteration:
        library = None
    if library is not None:
        name = "scipy.linalg._flapack"
        loader = importlib.machinery.ExtensionFileLoader(name, str(library))
        module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(name, library, loader=loader))
        loader.exec_module(module)
        return module.dposv
    try:  # pragma: no cover - another scipy layout
        from scipy.linalg.lapack import dposv
    except ImportError:  # pragma: no cover - scipy is optional
        return None
    return dposv


_dposv = _lapack_dposv()

# "down": tool z axis along -Z of the base (the gripper points at the table), tool x along +X. This assumes
# the end-effector frame's z axis is the approach direction (tool0 / ROS-Industrial convention).
ROTATION_DOWN = np.diag([1.0, -1.0, -1.0])
LIBRARY_SIZE = 8000  # random poses kept for seeding cold starts (~50 ms to build, 1 MB)
NEAREST_SEEDS = 8  # library poses tried first on a cold start
SEED_POOL = 4  # ...chosen among the NEAREST_SEEDS * SEED_POOL nearest,
SEED_SPREAD = 1.0  # ...each differing from the others by more than this on some joint (rad)
# The posture moves a joint by at most this fraction of its velocity limit per 30 Hz frame, and only on
# frames whose goal moved: toward mid-range, never the motion the user sees.
POSTURE_SPEED = 0.1
# Branch switching: seeds of the search for another solution when tracking is stuck (library poses, then
# random ones), and frames to wait after a search that found nothing before searching again.
SWITCH_RANDOM_SEEDS = 16
SWITCH_RETRY_FRAMES = 15
# ...iterations its descents may spend per frame (a seed that fails costs ~6, one that converges up to 16):
# the search is spread over frames so that no solve pays for all of it (24 seeds in one frame, ~10 ms, set the
# command path's p99).
SWITCH_ITERATIONS = 16
# ...a search that fails again with the goal within this of where the last one failed (metres) doubles the
# wait, up to SWITCH_RETRY_MAX frames: a goal held out of reach is not searched for every half second.
SWITCH_BACKOFF_M = 0.03
SWITCH_RETRY_MAX = 8 * SWITCH_RETRY_FRAMES
# ...and only once tracking misses by this much (metres, plus orientation_weight x radians): a lag of a few
# millimetres near a singularity is made up within frames, a move to another solution takes a second.
SWITCH_AFTER_M = 0.005
# A warm solve that misses retries from this many random postures within the frame's velocity reach.
REACH_SEEDS = 8
# Redundant arms: the limit weighting and the posture act once a joint is further from mid-range than this
# fraction of its half range; while every joint is nearer the middle the step is the plain damped least-squares
# one. Why: they cost more than the rest of a tracking step, and they matter where a joint heads into a limit,
# not mid-range (tracking accuracy on the benchmark paths is unchanged without them there).
NEAR_LIMIT = 0.3
# A tracking solve first takes up to this many plain steps without the descent's bookkeeping (see `_quick`).
QUICK_STEPS = 3
# A descent gives up once `patience` iterations in a row have not cut its error to this fraction (squared: of the
# cost): a reachable goal is converged on faster, and creeping toward the edge of the workspace on a goal just
# beyond it (0.5-1 % an iteration) cost a dozen iterations a frame for a closest pose a fraction of a mm closer.
STALL2 = 0.9**2


class IKResult(NamedTuple):
    """A solution: joint positions (always within limits) and how close the end effector got."""

    q: np.ndarray
    reachable: bool
    error_m: float  # position error of the returned q
    error_rad: float  # orientation error of the returned q (0 for a position-only goal)
    iterations: int


def orientation_goal(cfg: IKConfig) -> np.ndarray | None:
    """The configured orientation goal as a rotation matrix, or None for a position-only goal."""
    return ROTATION_DOWN.copy() if cfg.orientation == "down" else None


class Solver:
    """IK for one robot: warm-started from the last solution, restarts on cold starts."""

    def __init__(self, robot: Robot, cfg: IKConfig | None = None, seed: int = 0):
        self.robot = robot
        self.cfg = cfg or IKConfig()
        self.model = robot.model
        self.data = robot.model.createData()
        self.frame_id = robot.frame_id
        self.lower = robot.lower.copy()
        self.upper = robot.upper.copy()
        self.neutral = robot.neutral.copy()
        self.default_rot = orientation_goal(self.cfg)
        self._rng = np.random.default_rng(seed)
        # Seeds for cold starts: built once here so that no solve pays for it.
        self._library = _pose_library(robot, seed + 1, LIBRARY_SIZE)
        self._query = np.zeros(12)
        self._far2 = (1.1**2) * float(self._library[2].max())  # squared distance from the base origin
        self._row_weights = np.array([1.0, 1.0, 1.0, *(3 * [self.cfg.orientation_weight])])[:, None]
        # The quick 6D step solves on J and e without the row weights R = diag(1, 1, 1, w, w, w): with x = R^-1 y,
        # (R J W^-1 J^T R + d I) x = R (e - J p) is (J W^-1 J^T + d R^-2) y = e - J p, and the step
        # W^-1 (R J)^T x + p = W^-1 J^T y + p: the same step, a numpy call fewer (the damping takes R^-2).
        self._row_damping = np.diag(self._row_weights[:, 0] ** -2)
        # Posture of redundant arms: the null-space push away from the limits (see _limits).
        half = 0.5 * (self.upper - self.lower)
        self._posture_gain = self.cfg.posture_gain
        self._limit_terms = list(
            zip(
                (0.5 * (self.upper + self.lower)).tolist(),
                (1.0 / half).tolist(),
                (2.0 / half).tolist(),
                (-self._posture_gain * half).tolist(),
                (POSTURE_SPEED * robot.velocity / 30.0).tolist(),
            )
        )
        self._near_box = (
            (self.lower + (1.0 - NEAR_LIMIT) * half).tolist(),
            (self.upper - (1.0 - NEAR_LIMIT) * half).tolist(),
        )
        self._velocity = robot.velocity.copy()
        self._nq = robot.nq
        self._reach_dt: float | None = None  # the last dt given, and velocity x dt
        self._reach: list[float] = []
        self._tol_m2, self._tol_rad2 = self.cfg.tolerance_m**2, self.cfg.tolerance_rad**2
        self._tol_d2 = 8.0 * math.sin(0.5 * self.cfg.tolerance_rad) ** 2  # (see _quick)
        self._position_only = robot.position_only
        self._cache_q: np.ndarray | None = None  # the last q evaluated, and its Jacobian (see _descend)
        self._cache_J: np.ndarray | None = None
        self._eyes = {3: np.eye(3), 6: np.eye(6)}
        self._aim: tuple[float, float, float] | None = None  # the residual position tracking aims off by
        self._placement = self.data.oMf[self.frame_id]  # (a view: it follows every evaluation)
        self._last: np.ndarray | None = None  # the last warm solution, and the motion that led to it
        self._previous: np.ndarray | None = None  # the q the last warm solve started from
        self._limit_box = self.lower.tolist(), self.upper.tolist()
        self.q: np.ndarray | None = None  # where `track` starts from: its last solution, or `reset`'s q
        self._branch: np.ndarray | None = None  # the solution tracking is moving over to (see `_switch`)
        self._frame = 0  # warm solves continuing from the last solution
        self._resume_at = 0  # ...the one from which a search may start again (see `_switch`)
        self._seeds: list[np.ndarray] = []  # seeds of the search under way, not yet descended (see `_switch`)
        self._found: np.ndarray | None = None  # ...its solution nearest in time so far
        self._failed: np.ndarray | None = None  # the goal of the last search that found nothing
        self._wait = SWITCH_RETRY_FRAMES  # ...and the frames waited after it (every frame counts, tracked or not)
        self.switches = 0  # times tracking moved over to another solution
        # True: a warm solve leaves its share of the search for another solution to `search()`, which the caller
        # runs once it has used the solution (off its latency-critical path); else the next solve runs it first.
        self.defer_search = False
        self._pending: tuple | None = None  # (goal, q0, jump) of the share left to `search()`; jump None: moving over
        # Largest joint-space step per iteration (2-norm, rad): keeps each linearisation honest far away.
        self._max_step2 = 1.0**2
        self._lm = 0.1  # damping added per squared unit of task error
        self._error_clamp = 0.2  # metres
        self._clamp2 = self._error_clamp**2
        # Iterations a cold start may spend over all its seeds: bounds the stall (~3 ms) on an
        # out-of-reach goal, which otherwise tries every restart.
        self.cold_budget = 150
        self._patience = 3  # iterations without improvement before a descent gives up

    def solve(
        self,
        target_pos: np.ndarray,
        q_warm: np.ndarray | None = None,
        target_rot: np.ndarray | None = None,
        dt: float | None = None,
    ) -> IKResult:
        """Solve for `target_pos` (and `target_rot`, default from config); q_warm=None is a cold start.

        A warm solve stays on q_warm's branch unless tracking is stuck there (see `IKConfig.branch_switch`).
        With `dt` (seconds the arm has to get there), no joint moves further from q_warm than its velocity
        limit allows: a goal further away is reached over several solves, each `reachable=False` until it is,
        instead of by a jump.
        """
        target_pos = np.asarray(target_pos, dtype=float)
        if target_rot is None:
            target_rot = self.default_rot
        if self._position_only:
            target_rot = None
        # (a sum is finite iff every entry is, short of overflow: cheaper than np.isfinite(x).all() on 3-9 numbers)
        if not math.isfinite(sum(target_pos.tolist())) or (
            target_rot is not None and not math.isfinite(sum(target_rot.reshape(9).tolist()))
        ):
            raise ValueError("IK target is not finite")
        if q_warm is None:
            self._last, self._aim = None, None
            self._tracking()
            return self._cold(target_pos, target_rot)
        last = self._last
        continuing = q_warm is last  # (identity: the caller passes back the array this solver returned)
        if continuing:
            if self._pending is not None:
                self.search()  # (the caller did not)
            q0 = last
            self._frame += 1
        else:
            self._tracking()
            self._failed, self._aim = None, None
            q0 = np.minimum(np.maximum(np.asarray(q_warm, dtype=float), self.lower), self.upper)
            if not math.isfinite(q0 @ q0):
                q0 = np.where(np.isnan(q0), self.neutral, q0)  # NaN survives the clipping above
        if dt is not None and dt != self._reach_dt:
            self._reach_dt, self._reach = dt, (self._velocity * max(float(dt), 0.0)).tolist()
        redundant = self._nq > (3 if target_rot is None else 6)
        # Continuing from the last solution, its motion carries on (predictor-corrector): through a
        # singularity, where the task says nothing about one direction, an elbow passing straight keeps
        # bending the same way instead of stalling and bouncing back onto the mirrored branch. Not on a
        # redundant arm: there the motion would carry on in the null space, with nothing to stop it.
        predict = continuing and not redundant
        # The common tracking case first: the prediction, or a few steps from it, meet the goal within bounds.
        start = self._carried(q0, dt) if predict else q0
        result = None if start is None else self._quick(q0, start, target_pos, target_rot, dt, redundant)
        if result is None or not result.reachable:
            box = self._limit_box if dt is None else self._velocity_box(q0)
            if result is not None:  # (steps within the bounds that missed the goal: the descent goes on from there)
                done = result.iterations
                budget = self.cfg.max_iterations - done
                result = self._descend(result.q, target_pos, target_rot, budget, False, box, posture_step=False)
                result = result._replace(iterations=result.iterations + done)
            else:
                start = _clip(q0 + (q0 - self._previous), box) if predict else q0
                result = self._descend(start, target_pos, target_rot, self.cfg.max_iterations, False, box)
        if not result.reachable and continuing and dt is not None:
            result = self._retry_within_reach(result, target_pos, target_rot, box)
        if result.reachable:
            if self._branch is not None:
                self._tracking()  # arrived on the way over to another solution: tracking again
            # (else a search under way and the wait after a failed one carry on: a goal at the edge of the
            # workspace, in and out of reach from frame to frame, would otherwise start a search every time)
        elif self._branch is not None:
            if self._seeds:  # (with dt the move starts at the first find; a nearer one found on the way takes over)
                if self.defer_search:
                    self._pending = (target_pos, target_rot, q0, None)
                else:
                    self._found = self._branch
                    self._branch = self._search(target_pos, target_rot, q0)
            result = self._move_over(q0, target_pos, target_rot, dt is None, box)
        elif continuing and self.cfg.branch_switch:
            result = self._switch(result, q0, target_pos, target_rot, dt is None, box)
        self._previous, self._last = q0, result.q
        return result

    def reset(self, q: np.ndarray | None) -> None:
        """Start `track` from measured joint positions `q` (e.g. the robot's state on resuming); None: cold."""
        if q is not None:
            q = np.asarray(q, dtype=float)
            if q.shape != (self.robot.nq,) or not math.isfinite(q @ q):
                raise ValueError(f"IK reset: need {self.robot.nq} finite joint positions, got {q.tolist()}")
            q = np.minimum(np.maximum(q, self.lower), self.upper)
        self.q = q
        self._last = None
        self._tracking()

    def track(self, target_pos: np.ndarray, target_rot: np.ndarray | None = None, dt: float | None = None) -> IKResult:
        """`solve` warm from the last tracked solution (or the q given to `reset`); cold before either."""
        result = self.solve(target_pos, self.q, target_rot, dt)
        self.q = result.q
        return result

    def _velocity_box(self, q0: np.ndarray) -> tuple[list, list]:
        """The velocity box around q0 within the joint limits, as Python floats (cheap on 6-7 joints)."""
        lo, hi = [], []
        for x, r, low, high in zip(q0.tolist(), self._reach, *self._limit_box):
            lo.append(low if x - r < low else x - r)
            hi.append(high if x + r > high else x + r)
        return lo, hi

    def _inside(self, q: list[float], q0: np.ndarray, dt: float | None) -> bool:
        """Whether q lies within the joint limits and (with dt) the velocity box around q0."""
        if dt is None:
            return _within_list(q, self._limit_box)
        for x, x0, r, low, high in zip(q, q0.tolist(), self._reach, *self._limit_box):
            if x < low or x > high or x - x0 > r or x0 - x > r:
                return False
        return True

    def _quick(
        self,
        q0: np.ndarray,
        start: np.ndarray,
        p_goal: np.ndarray,
        r_goal: np.ndarray | None,
        dt: float | None,
        redundant: bool,
    ) -> IKResult | None:
        """Up to QUICK_STEPS steps from `start`, the steps `_descend` takes, without its bookkeeping (a frame of a
        smooth path rarely needs more). The result once a pose meets the goal; else the last pose (not reachable)
        for the descent to go on from; None if a step leaves the bounds or makes the error grow (the descent
        handles those from `start`). The caller has checked that `start` lies within the bounds."""
        if r_goal is None:
            return self._quick_position(q0, start, p_goal, dt, redundant)
        J = self._cache_J if start is self._cache_q else self._evaluate(start)
        placement = self._placement
        w_rot = self.cfg.orientation_weight
        w_rot2 = w_rot * w_rot
        tol_m2, tol_d2, clamp2 = self._tol_m2, self._tol_d2, self._clamp2
        g0, g1, g2 = p_goal.tolist()
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = r_goal.tolist()
        q, weight, posture, last_cost, it = start, None, None, math.inf, 0
        while True:
            # (Python floats: on 3 + 9 numbers the error costs less than the numpy calls and log3 would)
            (r00, r01, r02, t0), (r10, r11, r12, t1), (r20, r21, r22, t2), _ = placement.homogeneous.tolist()
            e0, e1, e2 = g0 - t0, g1 - t1, g2 - t2
            err2 = e0 * e0 + e1 * e1 + e2 * e2
            # |R_goal - R|_F^2 = 8 sin^2(angle / 2), the angle of R_goal R^T (log3's norm), without cancellation
            d2 = (
                (a00 - r00) ** 2 + (a01 - r01) ** 2 + (a02 - r02) ** 2 + (a10 - r10) ** 2 + (a11 - r11) ** 2
                + (a12 - r12) ** 2 + (a20 - r20) ** 2 + (a21 - r21) ** 2 + (a22 - r22) ** 2
            )
            rot = 2.0 * math.asin(min(1.0, math.sqrt(0.125 * d2)))
            if err2 <= tol_m2 and d2 <= tol_d2:
                return IKResult(q, True, math.sqrt(err2), rot, it)
            rot2 = rot * rot
            cost = err2 + w_rot2 * rot2
            if cost >= last_cost:
                return None
            if it == QUICK_STEPS:
                return IKResult(q, False, math.sqrt(err2), rot, it)
            last_cost, size2 = cost, err2
            if err2 > clamp2:  # (see _descend)
                scale = math.sqrt(clamp2 / err2)
                e0, e1, e2, size2 = e0 * scale, e1 * scale, e2 * scale, clamp2
            if rot < 2.0:
                # log3(R_goal R^T) = angle / sin(angle) x its skew part (m21 - m12, m02 - m20, m10 - m01) / 2
                v0 = 0.5 * (a20 * r10 + a21 * r11 + a22 * r12 - a10 * r20 - a11 * r21 - a12 * r22)
                v1 = 0.5 * (a00 * r20 + a01 * r21 + a02 * r22 - a20 * r00 - a21 * r01 - a22 * r02)
                v2 = 0.5 * (a10 * r00 + a11 * r01 + a12 * r02 - a00 * r10 - a01 * r11 - a02 * r12)
                sine = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                k = rot / sine if sine > 0.0 else 1.0
                e = np.array((e0, e1, e2, k * v0, k * v1, k * v2))  # (unweighted: see _row_damping)
            else:  # (near a half turn the skew part vanishes: log3 handles it)
                e = np.concatenate(((e0, e1, e2), pin.log3(r_goal.dot(placement.rotation.T))))
            size2 += w_rot2 * rot2
            if it == 0 and redundant:
                weight, posture = self._limits(q)  # (as in _descend: weights kept, posture on the first step)
            q = q + self._step(J, e, posture, self.cfg.damping + self._lm * size2, weight, dt is None,
                               ridge=self._row_damping)
            posture = None
            if not self._inside(q.tolist(), q0, dt):
                return None
            J = self._evaluate(q)
            it += 1

    def _quick_position(
        self, q0: np.ndarray, start: np.ndarray, p_goal: np.ndarray, dt: float | None, redundant: bool
    ) -> IKResult | None:
        """`_quick` for a position goal, in Python floats (on 3 rows and 6-7 joints a numpy call costs more than
        the arithmetic it does). The first step aims off: it leaves a residual (the kinematics' curvature over the
        step), and on a smooth path that is nearly the last frame's, so aiming past the goal by it saves a step.
        (6D goals do not aim off: on the 7-joint arm it missed more frames on the wide paths.)"""
        J = self._cache_J if start is self._cache_q else self._evaluate(start)
        placement = self._placement
        g0, g1, g2 = p_goal.tolist()
        tol_m2, clamp2 = self._tol_m2, self._clamp2
        q, weight, last, it, learn = start, None, math.inf, 0, False
        aim, self._aim = self._aim, None
        while True:
            t0, t1, t2 = placement.translation.tolist()
            e0, e1, e2 = g0 - t0, g1 - t1, g2 - t2
            err2 = e0 * e0 + e1 * e1 + e2 * e2
            if it == 1 and learn:  # what the first step left over, had it not aimed off: the next frame's aim
                self._aim = (e0, e1, e2) if aim is None else (e0 + aim[0], e1 + aim[1], e2 + aim[2])
            if err2 <= tol_m2:
                return IKResult(q, True, math.sqrt(err2), 0.0, it)
            if err2 >= last:
                return None
            if it == QUICK_STEPS:
                return IKResult(q, False, math.sqrt(err2), 0.0, it)
            last, size2 = err2, err2
            if err2 > clamp2:  # (see _descend)
                scale = math.sqrt(clamp2 / err2)
                e0, e1, e2, size2 = e0 * scale, e1 * scale, e2 * scale, clamp2
            if it == 0:
                learn = size2 == err2  # (a clamped first step: a far goal, nothing to learn from)
                if learn and aim is not None:
                    e0, e1, e2 = e0 + aim[0], e1 + aim[1], e2 + aim[2]
            first = redundant and it == 0
            dq, weight = self._position_step(J, (e0, e1, e2), q, self.cfg.damping + self._lm * size2, first, weight, dt)
            if dq is None:
                return None
            stepped = self._stepped(q, q0, dq, dt)
            if stepped is None:
                return None
            q = np.array(stepped)
            J = self._evaluate(q)
            it += 1

    def _carried(self, q0: np.ndarray, dt: float | None) -> np.ndarray | None:
        """q0 plus the motion that led to it, or None if that leaves the bounds (see `_inside`)."""
        carried = []
        if dt is None:
            for x, y, low, high in zip(q0.tolist(), self._previous.tolist(), *self._limit_box):
                c = x + x - y
                if c < low or c > high:
                    return None
                carried.append(c)
        else:  # (the motion carried on is x - y: within the velocity box iff |x - y| <= reach)
            for x, y, r, low, high in zip(q0.tolist(), self._previous.tolist(), self._reach, *self._limit_box):
                c = x + x - y
                if c < low or c > high or x - y > r or y - x > r:
                    return None
                carried.append(c)
        return np.array(carried)

    def _stepped(self, q: np.ndarray, q0: np.ndarray, dq: list, dt: float | None) -> list | None:
        """q + dq as Python floats, or None if that leaves the joint limits or (with dt) the velocity box around q0."""
        out = []
        if dt is None:
            for x, d, low, high in zip(q.tolist(), dq, *self._limit_box):
                x += d
                if x < low or x > high:
                    return None
                out.append(x)
            return out
        for x, d, x0, r, low, high in zip(q.tolist(), dq, q0.tolist(), self._reach, *self._limit_box):
            x += d
            if x < low or x > high or x - x0 > r or x0 - x > r:
                return None
            out.append(x)
        return out

    def _retry_within_reach(
        self, missed: IKResult, p_goal: np.ndarray, r_goal: np.ndarray | None, box: tuple[list, list]
    ) -> IKResult:
        """Descents from random postures within this frame's reach; the first that reaches the goal, else the
        closest pose of all (the descent from the last solution can stall at a joint limit where another
        posture within reach meets the goal)."""
        lower, upper = np.array(box[0]), np.array(box[1])
        best = missed
        for _ in range(REACH_SEEDS):
            trial = self._descend(self._rng.uniform(lower, upper), p_goal, r_goal, self.cfg.max_iterations, False, box)
            if trial.reachable:
                return trial
            if (
                trial.error_m + self.cfg.orientation_weight * trial.error_rad
                < best.error_m + self.cfg.orientation_weight * best.error_rad
            ):
                best = trial
        if best.q is not self._cache_q:
            self._evaluate(best.q)  # (the Jacobian cache follows the returned q)
        return best

    def _switch(
        self,
        stuck: IKResult,
        q0: np.ndarray,
        p_goal: np.ndarray,
        r_goal: np.ndarray | None,
        jump: bool,
        box: tuple[list, list],
    ) -> IKResult:
        """Tracking missed the goal: search on for the solution nearest in time; move over to the first found (with
        dt), or jump to the nearest once the search is done (no dt)."""
        if self._frame < self._resume_at or p_goal.dot(p_goal) > self._far2:
            return stuck  # (a search found nothing a moment ago, or the goal is beyond the arm's reach)
        if stuck.error_m + self.cfg.orientation_weight * stuck.error_rad < SWITCH_AFTER_M:
            return stuck  # a small lag (e.g. near a singularity) that tracking makes up on its own
        if self.defer_search:
            self._pending = (p_goal, r_goal, q0, jump)
            return stuck
        return stuck if self._search_share(p_goal, r_goal, q0, jump) is None else self._move_over(
            q0, p_goal, r_goal, jump, box)

    def search(self) -> None:
        """Run the share of the search for another solution that the last solve left (with `defer_search`); the next
        solve moves over to what it found."""
        if self._pending is None:
            return
        p_goal, r_goal, q0, jump = self._pending
        self._pending = None
        if jump is None:  # (moving over already: a nearer solution found on the way takes over)
            self._found = self._branch
            self._branch = self._search(p_goal, r_goal, q0)
        else:
            self._search_share(p_goal, r_goal, q0, jump)

    def _search_share(
        self, p_goal: np.ndarray, r_goal: np.ndarray | None, q0: np.ndarray, jump: bool
    ) -> np.ndarray | None:
        """One frame's share of the search: the solution to move over to once it is chosen, else None."""
        if not self._seeds:  # (a new search: choosing its seeds takes ~0.3 ms, the library's nearest poses)
            self._seeds = self._nearest_seeds(p_goal, r_goal, NEAREST_SEEDS)
            self._seeds += [self._rng.uniform(self.lower, self.upper) for _ in range(SWITCH_RANDOM_SEEDS)]
        found = self._search(p_goal, r_goal, q0)
        if self._seeds and (jump or found is None):
            return None  # (searching on next frame; without dt the caller would head for every find in turn)
        self._branch = found
        if found is None:
            near = self._failed is not None and np.linalg.norm(p_goal - self._failed) < SWITCH_BACKOFF_M
            self._wait = min(2 * self._wait, SWITCH_RETRY_MAX) if near else SWITCH_RETRY_FRAMES
            self._failed, self._resume_at = p_goal.copy(), self._frame + self._wait
            return None
        self._failed = None
        self.switches += 1
        return found

    def _search(self, p_goal: np.ndarray, r_goal: np.ndarray | None, q0: np.ndarray) -> np.ndarray | None:
        """Descents from the next seeds, SWITCH_ITERATIONS' worth: of the solutions found so far (each of the goal
        of its frame: `_move_over` follows the goal from there), the one q0 reaches first."""
        best = self._found
        best_time = math.inf if best is None else float(np.max(np.abs(best - q0) / self._velocity))
        spent = 0
        while self._seeds and spent < SWITCH_ITERATIONS:
            trial = self._descend(self._seeds.pop(0).copy(), p_goal, r_goal, self.cfg.max_iterations, cold=True)
            spent += trial.iterations + 1  # (+1: the evaluation at the seed)
            if trial.reachable:
                duration = float(np.max(np.abs(trial.q - q0) / self._velocity))
                if duration < best_time:
                    best, best_time = trial.q, duration
        self._found = best if self._seeds else None
        return best

    def _tracking(self) -> None:
        """Back to plain tracking: no move over under way, no search."""
        self._branch, self._resume_at, self._seeds, self._found, self._pending = None, 0, [], None, None

    def _move_over(
        self,
        q0: np.ndarray,
        p_goal: np.ndarray,
        r_goal: np.ndarray | None,
        jump: bool,
        box: tuple[list, list],
    ) -> IKResult:
        """One frame of the move to the other solution, which follows the goal; tracking again once there."""
        branch = self._descend(self._branch, p_goal, r_goal, self.cfg.max_iterations)
        if not branch.reachable:  # the goal moved where that solution does not follow: back to tracking
            self._branch = None
            return self._descend(q0, p_goal, r_goal, self.cfg.max_iterations, False, box)
        if jump:
            self._tracking()
            return branch
        step = _clip(branch.q, box)
        if step is branch.q:
            self._tracking()  # within this frame's reach: arrived
            return self._descend(step, p_goal, r_goal, self.cfg.max_iterations, False, box)
        self._branch = branch.q
        landed = self._descend(step, p_goal, r_goal, self.cfg.max_iterations, False, box)
        if landed.reachable:  # a solution within this frame's reach on the way over: tracking from there
            self._tracking()
            return landed
        return self._descend(step, p_goal, r_goal, 0)  # (not the descent's pose: it may head back)

    def _cold(self, p_goal: np.ndarray, r_goal: np.ndarray | None) -> IKResult:
        """Descents from the neutral posture, the nearest library poses, then random seeds; best kept."""
        best: IKResult | None = None
        iterations = 0
        for seed in self._cold_starts(p_goal, r_goal):
            trial = self._descend(seed.copy(), p_goal, r_goal, self.cfg.max_iterations, cold=True)
            iterations += trial.iterations
            if best is None or (trial.reachable, -trial.error_m) > (best.reachable, -best.error_m):
                best = trial
            if best.reachable or iterations >= self.cold_budget:
                break
        return IKResult(best.q, best.reachable, best.error_m, best.error_rad, iterations)

    def _cold_starts(self, p_goal: np.ndarray, r_goal: np.ndarray | None):
        """Start postures of a cold solve, most promising first."""
        # Position goals start from the neutral posture (comfortable, and nearly always converges);
        # 6D goals first try library poses whose end effector already looks like the goal.
        if r_goal is None:
            yield self.neutral
            yield from self._nearest_seeds(p_goal, r_goal, NEAREST_SEEDS)
        else:
            yield from self._nearest_seeds(p_goal, r_goal, NEAREST_SEEDS)
            yield self.neutral
        if p_goal @ p_goal > self._far2:
            return  # beyond any pose of the library by 10 %: out of reach, restarts would not help
        for _ in range(self.cfg.cold_restarts):
            yield self._rng.uniform(self.lower, self.upper)

    def _nearest_seeds(self, p_goal: np.ndarray, r_goal: np.ndarray | None, k: int) -> list[np.ndarray]:
        """The k library poses whose end effector is closest to the goal (metres + weighted radians)."""
        lib_q, lib_features, lib_sq = self._library
        # |p_i - p|^2 + w^2 (3 - tr(R_goal^T R_i)) == lib_sq_i + features_i . v + const: one mat-vec.
        # (3 - trace grows monotonically with the angle between the two rotations.)
        v = self._query
        v[:3] = -2.0 * p_goal
        if r_goal is None:
            v[3:] = 0.0
        else:
            v[3:] = -(self.cfg.orientation_weight**2) * r_goal.reshape(9)
        cost = v @ lib_features  # features stored (12, N): ~3x faster than (N, 12) @ v
        cost += lib_sq
        pool = min(len(cost) - 1, k * SEED_POOL)
        idx = np.argpartition(cost, pool)[:pool]
        candidates = lib_q[idx[np.argsort(cost[idx])]]
        # Why: neighbours of a seed that fails (a limit, a bad branch) tend to fail the same way;
        # seeds that differ in joint space give the restarts a real second chance.
        by_joint = np.ascontiguousarray(candidates.T)  # reducing over a leading axis: ~10x faster
        apart = (np.abs(by_joint[:, :, None] - by_joint[:, None, :]).max(axis=0) > SEED_SPREAD).tolist()
        chosen: list[int] = []
        for i, row in enumerate(apart):
            if all(row[j] for j in chosen):
                chosen.append(i)
                if len(chosen) == k:
                    break
        return [candidates[i] for i in chosen]

    def _evaluate(self, q: np.ndarray) -> np.ndarray:
        """The task Jacobian at q; data.oMf then holds q's end-effector placement (see `_descend`)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        self._cache_q, self._cache_J = q, J
        return J

    def _descend(
        self,
        q: np.ndarray,
        p_goal: np.ndarray,
        r_goal: np.ndarray | None,
        max_iter: int,
        cold: bool = False,
        box: tuple[list, list] | None = None,
        posture_step: bool = True,
    ) -> IKResult:
        """Damped least-squares iterations from q, every iterate within `box` (default: the joint limits); the
        posture acts on the first step unless `posture_step` is False (the first step was taken already)."""
        capped = box is None or box is self._limit_box  # (else the velocity box bounds every step)
        if box is None:
            box = self._limit_box
        placement = self.data.oMf[self.frame_id]  # (a view: it follows every evaluation below)
        cfg = self.cfg
        tol_m2, tol_rad2 = self._tol_m2, self._tol_rad2
        w_rot = cfg.orientation_weight
        w_rot2 = w_rot * w_rot
        six_d = r_goal is not None
        redundant = self._nq > (6 if six_d else 3)
        clamp2 = self._error_clamp**2
        abort_at = 5 if cold else -1
        best_q, best_cost, first_cost = q, math.inf, math.inf
        progress_cost, progress_it = math.inf, 0  # the cost at the last iteration that cut the error by STALL
        weight = None
        # Why the cache: the previous solve ended by evaluating this very q; a warm start from its result
        # (the tracking case) skips one Pinocchio call, often all the calls but the one after the step.
        J = self._cache_J if q is self._cache_q else self._evaluate(q)
        it = 0
        while True:
            e = p_goal - placement.translation
            err2 = e.dot(e)  # (ndarray.dot: about half the cost of @ on arrays this small)
            if six_d:
                e_rot = pin.log3(r_goal.dot(placement.rotation.T))  # world-frame rotation vector
                rot2 = e_rot.dot(e_rot)
                cost = err2 + w_rot2 * rot2
            else:
                rot2 = 0.0
                cost = err2
            if err2 <= tol_m2 and rot2 <= tol_rad2:
                return IKResult(q, True, math.sqrt(err2), math.sqrt(rot2), it)
            if it == 0:
                first_cost = cost
            if cost < best_cost:
                best_q, best_cost = q, cost
                if cost < STALL2 * progress_cost:
                    progress_cost, progress_it = cost, it
            if it - progress_it >= self._patience:
                break  # no real progress for a while: the goal is out of reach, keep the closest pose
            if it >= max_iter or (it == abort_at and cost > 0.01 * first_cost):
                break  # (a cold seed that has not cut its error tenfold in 5 iterations rarely converges)
            it += 1
            size2 = err2
            if err2 > clamp2:
                # Error clamping (Buss): far goals pull with a bounded error, so the damping below stays
                # moderate and an out-of-reach goal is approached at full speed, not crawled towards.
                e *= math.sqrt(clamp2 / err2)
                size2 = clamp2
            if six_d:
                A = J * self._row_weights
                e = np.concatenate((e, w_rot * e_rot))
                size2 += w_rot2 * rot2
            else:
                A = J[:3]
            posture = None
            if it == 1 and redundant:
                # Joints near a limit are made expensive to move (weighted least norm), so the others take the
                # motion over before the arm is trapped at a limit, and the posture pushes them back out. The
                # push acts on the first step only: a goal that holds still leaves the arm still, and the
                # later iterations converge on the task alone.
                weight, posture = self._limits(q)
                if not posture_step:
                    posture = None
            # Damping grows with the error (Levenberg-Marquardt style): large steps stay stable far from
            # the goal and near singularities, and vanishes at convergence so the goal is met exactly.
            damping = cfg.damping + self._lm * size2
            dq = self._step(A, e, posture, damping, weight, capped)
            q_new = q + dq
            if _clip(q_new, box) is not q_new:
                q_new = self._box(q, q_new, A, e, posture, damping, weight, box, capped)
            q = q_new
            J = self._evaluate(q)
        if best_q is not q:
            J = self._evaluate(best_q)
        q = best_q
        e = p_goal - placement.translation
        err_m = math.sqrt(e @ e)
        err_rad = float(np.linalg.norm(pin.log3(r_goal @ placement.rotation.T))) if six_d else 0.0
        return IKResult(q, err_m <= cfg.tolerance_m and err_rad <= cfg.tolerance_rad, err_m, err_rad, it)

    def _position_step(
        self,
        J: np.ndarray,
        e: tuple[float, float, float],
        q: np.ndarray,
        damping: float,
        first: bool,
        weight: list | None,
        dt: float | None,
    ) -> tuple[list | None, list | None]:
        """`_step` for a position goal (3 rows) in Python floats, the limit weights and posture (`_limits`) worked
        out in the same pass over the joints: on 6-7 joints a dozen numpy calls cost about twice this. With
        `first` the weights and posture come from q (redundant arms, first step), else `weight` is kept and there
        is no posture; without dt the step is bounded as in `_step`. Returns (dq, weights), or (None, weight) if the
        damped matrix is not numerically SPD."""
        r0, r1, r2 = J[:3].tolist()
        e0, e1, e2 = e
        m00 = m11 = m22 = damping
        m01 = m02 = m12 = 0.0
        push = None
        if first:
            joints = q.tolist()
            if not _within_list(joints, self._near_box):
                weight, push = [], []
                for qi, a, b, c, (mid, inv_half, two, gain, cap) in zip(joints, r0, r1, r2, self._limit_terms):
                    u = (qi - mid) * inv_half  # (as in _limits)
                    u2 = u * u
                    w = 1.0 - u2
                    w = 1.0 / (1.0 + (u if u > 0.0 else -u) * two / (w * w + 1e-24))
                    p = gain * u2 * u
                    p = cap if p > cap else -cap if p < -cap else p
                    weight.append(w)
                    push.append(p)
                    wa, wb, wc = w * a, w * b, w * c
                    m00, m01, m02 = m00 + wa * a, m01 + wa * b, m02 + wa * c
                    m11, m12, m22 = m11 + wb * b, m12 + wb * c, m22 + wc * c
                    e0, e1, e2 = e0 - a * p, e1 - b * p, e2 - c * p
        elif weight is not None:
            for a, b, c, w in zip(r0, r1, r2, weight):
                wa, wb, wc = w * a, w * b, w * c
                m00, m01, m02 = m00 + wa * a, m01 + wa * b, m02 + wa * c
                m11, m12, m22 = m11 + wb * b, m12 + wb * c, m22 + wc * c
        if weight is None:
            for a, b, c in zip(r0, r1, r2):
                m00, m01, m02 = m00 + a * a, m01 + a * b, m02 + a * c
                m11, m12, m22 = m11 + b * b, m12 + b * c, m22 + c * c
        # (Cholesky of the 3x3 matrix, then the two triangular solves)
        if m00 <= 0.0:
            return None, weight
        l00 = math.sqrt(m00)
        l10, l20 = m01 / l00, m02 / l00
        d11 = m11 - l10 * l10
        if d11 <= 0.0:
            return None, weight
        l11 = math.sqrt(d11)
        l21 = (m12 - l20 * l10) / l11
        d22 = m22 - l20 * l20 - l21 * l21
        if d22 <= 0.0:
            return None, weight
        l22 = math.sqrt(d22)
        y0 = e0 / l00
        y1 = (e1 - l10 * y0) / l11
        x2 = (e2 - l20 * y0 - l21 * y1) / l22 / l22
        x1 = (y1 - l21 * x2) / l11
        x0 = (y0 - l10 * x1 - l20 * x2) / l00
        if weight is None:
            dq = [a * x0 + b * x1 + c * x2 for a, b, c in zip(r0, r1, r2)]
        elif push is None:
            dq = [w * (a * x0 + b * x1 + c * x2) for a, b, c, w in zip(r0, r1, r2, weight)]
        else:
            dq = [w * (a * x0 + b * x1 + c * x2) + p for a, b, c, w, p in zip(r0, r1, r2, weight, push)]
        if dt is None:
            size2 = sum(d * d for d in dq)
            if size2 > self._max_step2:
                scale = math.sqrt(self._max_step2 / size2)
                dq = [d * scale for d in dq]
        return dq, weight

    def _box(
        self,
        q: np.ndarray,
        q_new: np.ndarray,
        A: np.ndarray,
        e: np.ndarray,
        posture: np.ndarray | None,
        damping: float,
        weight: np.ndarray | None,
        box: tuple[list, list],
        capped: bool,
    ) -> np.ndarray:
        """The step from q to q_new leaves `box`: those joints stop at the bound, the others re-solve."""
        # Box constraint: so the task keeps progressing with the free joints (no stall at a limit).
        q_clip = _clip(q_new, box)
        keep = q_clip == q_new
        frozen = np.where(keep, 0.0, q_clip - q)
        dq = self._step(
            A * keep, e - A.dot(frozen), None if posture is None else posture * keep, damping, weight, capped
        )
        dq += frozen
        return _clip(q + dq, box)

    def _limits(self, q: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Per-joint weights and null-space posture step of a redundant arm, from where q is in its range.

        With u = (q - mid) / half range: weight = 1 / (1 + |dH/dq|), H the joint-limit barrier of Chan and
        Dubey (1995), |dH/dq| = 2 |u| / (half range (1 - u^2)^2): 1 mid-range, -> 0 at a limit, so the other
        joints take the motion over (weighted least norm, W^-1 = diag(weight)). posture = -posture_gain u^3
        half range: a pull toward mid-range that grows with the cube of the distance, never faster than
        POSTURE_SPEED of the velocity limit. Neither (None, None) while every joint is within NEAR_LIMIT half ranges
        of mid-range.
        """
        joints = q.tolist()
        if _within_list(joints, self._near_box):
            return None, None
        # (Python floats: on 6-7 joints a dozen numpy calls cost ~3x this loop; one array for both halves)
        weight, posture = [], []
        for qi, (mid, inv_half, two, gain, cap) in zip(joints, self._limit_terms):
            u = (qi - mid) * inv_half
            u2 = u * u
            w = 1.0 - u2
            weight.append(1.0 / (1.0 + (u if u > 0.0 else -u) * two / (w * w + 1e-24)))
            push = gain * u2 * u
            posture.append(cap if push > cap else -cap if push < -cap else push)
        both = np.array(weight + posture)
        return both[: self._nq], (both[self._nq :] if self._posture_gain > 0 else None)

    def _step(
        self,
        A: np.ndarray,
        e: np.ndarray,
        posture: np.ndarray | None,
        damping: float,
        weight: np.ndarray | None,
        capped: bool,
        ridge: np.ndarray | None = None,
    ) -> np.ndarray:
        """Damped (weighted) least-squares step on the task plus `posture` (a joint step) in its null space;
        `ridge` is the damping's matrix (identity by default)."""
        # W^-1 A^T (A W^-1 A^T + damping I)^-1 (e - A p) + p == W^-1 A+ e + (I - A+ A) p (A+ weighted): one
        # small (3x3 or 6x6) SPD solve, by LAPACK's Cholesky, for task and posture.
        rhs = e if posture is None else e - A.dot(posture)
        AW = A if weight is None else A * weight
        M = AW.dot(A.T)
        M += damping * (self._eyes[len(e)] if ridge is None else ridge)
        if _dposv is not None:
            _, x, info = _dposv(M.T, rhs, overwrite_a=1)  # (M.T: the Fortran-ordered view LAPACK takes uncopied)
            if info != 0:  # pragma: no cover - not numerically SPD
                x = np.linalg.solve(M, rhs)
        else:  # pragma: no cover - no scipy
            x = np.linalg.solve(M, rhs)
        dq = AW.T.dot(x)
        if posture is not None:
            dq += posture
        if capped:  # (a velocity box bounds the step already)
            size2 = dq.dot(dq)
            if size2 > self._max_step2:
                dq *= math.sqrt(self._max_step2 / size2)
        return dq


def _clip(q: np.ndarray, box: tuple[list, list]) -> np.ndarray:
    """q itself when within the box, else q clipped to it."""
    return q if _within(q, box) else np.minimum(np.maximum(q, box[0]), box[1])


def _within(q: np.ndarray, box: tuple[list, list]) -> bool:
    """Whether q lies within the box (bounds as Python floats: a loop is cheaper than numpy on 6-7 joints)."""
    return _within_list(q.tolist(), box)


def _within_list(q: list[float], box: tuple[list, list]) -> bool:
    for x, lo, hi in zip(q, *box):
        if x < lo or x > hi:
            return False
    return True


# Pose libraries by robot and seed: bindings driving the same arm share one (read-only) instead of each
# building its own at start.
_LIBRARIES: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _pose_library(robot: Robot, seed: int, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random configurations, their end-effector features (12, N): position, flattened rotation; |position|^2."""
    key = (robot.urdf_text, robot.frame_id, robot.lower.tobytes(), robot.upper.tobytes(), seed, size)
    if key not in _LIBRARIES:
        library = _build_library(robot, np.random.default_rng(seed), size)
        for array in library:
            array.flags.writeable = False
        _LIBRARIES[key] = library
    return _LIBRARIES[key]


def _build_library(robot: Robot, rng: np.random.Generator, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    qs = rng.uniform(robot.lower, robot.upper, size=(size, robot.nq))
    model, data, fid = robot.model, robot.model.createData(), robot.frame_id
    features = np.empty((size, 12))
    for i, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        features[i, :3] = data.oMf[fid].translation
        features[i, 3:] = data.oMf[fid].rotation.reshape(9)
    return qs, np.ascontiguousarray(features.T), np.einsum("ij,ij->i", features[:, :3], features[:, :3])

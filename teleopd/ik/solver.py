"""Warm-started damped least-squares IK with a null-space posture task and box-constrained joints.

Each iteration solves (J J^T + lambda I) x = e - J p and steps dq = J^T x + p: the damped least-squares
step on the task (position, or position and weighted orientation) plus the posture pull p towards the
neutral posture projected into the task's null space, so redundant joints stay comfortable instead of
drifting to their limits. lambda grows with the (clamped) error, the step is bounded, and joints that
would leave their range are frozen at the bound while the others re-solve. Warm solves start from the
previous solution and never restart, so a continuous path gives a continuous solution (no branch flips);
cold solves try the neutral posture, the nearest poses of a precomputed library, then random restarts.
A Solver keeps Pinocchio data and is not thread-safe: one per robot binding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from teleopd.config import IKConfig
from teleopd.ik.model import Robot

try:  # LAPACK's SPD solver without numpy.linalg's per-call overhead (~1 us instead of ~4 us)
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy is optional
    _dposv = None

# "down": tool z axis along -Z of the base (the gripper points at the table), tool x along +X. This assumes
# the end-effector frame's z axis is the approach direction (tool0 / ROS-Industrial convention).
ROTATION_DOWN = np.diag([1.0, -1.0, -1.0])
LIBRARY_SIZE = 8000  # random poses kept for seeding cold starts (~50 ms to build, 1 MB)
NEAREST_SEEDS = 8  # library poses tried first on a cold start
SEED_POOL = 4  # ...chosen among the NEAREST_SEEDS * SEED_POOL nearest,
SEED_SPREAD = 1.0  # ...each differing from the others by more than this on some joint (rad)


@dataclass(frozen=True)
class IKResult:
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
        self._library = _pose_library(robot, np.random.default_rng(seed + 1), LIBRARY_SIZE)
        self._query = np.zeros(12)
        self._far2 = (1.1**2) * float(self._library[2].max())  # squared distance from the base origin
        self._eye3 = np.eye(3)
        self._eye6 = np.eye(6)
        self._zeros = np.zeros(robot.nq)
        # The posture pull moves a joint by at most a quarter of its velocity limit over a 30 Hz frame per
        # iteration: starting far from the neutral posture drifts back gently instead of jumping.
        self._posture_cap = 0.25 * robot.velocity / 30.0
        self._posture_cap_neg = -self._posture_cap
        # Largest joint-space step per iteration (2-norm, rad): keeps each linearisation honest far away.
        self._max_step2 = 1.0**2
        self._lm = 0.1  # damping added per squared unit of task error
        self._error_clamp = 0.2  # metres
        # Iterations a cold start may spend over all its seeds: bounds the stall (~3 ms) on an
        # out-of-reach goal, which otherwise tries every restart.
        self.cold_budget = 150
        self._patience = 3  # iterations without improvement before a descent gives up

    def solve(
        self, target_pos: np.ndarray, q_warm: np.ndarray | None = None, target_rot: np.ndarray | None = None
    ) -> IKResult:
        """Solve for `target_pos` (and `target_rot`, default from config); q_warm=None is a cold start."""
        target_pos = np.asarray(target_pos, dtype=float)
        if target_rot is None:
            target_rot = self.default_rot
        if self.robot.position_only:
            target_rot = None
        # (x @ x is finite iff every entry is: cheaper than np.isfinite(x).all() on 3-9 numbers)
        if not math.isfinite(target_pos @ target_pos) or (
            target_rot is not None and not math.isfinite(target_rot.reshape(9) @ target_rot.reshape(9))
        ):
            raise ValueError("IK target is not finite")
        if q_warm is not None:
            q0 = np.minimum(np.maximum(np.asarray(q_warm, dtype=float), self.lower), self.upper)
            if not math.isfinite(q0 @ q0):
                q0 = np.where(np.isnan(q0), self.neutral, q0)  # NaN survives the clipping above
            return self._descend(q0, target_pos, target_rot, self.cfg.max_iterations)
        return self._cold(target_pos, target_rot)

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

    def _descend(
        self, q: np.ndarray, p_goal: np.ndarray, r_goal: np.ndarray | None, max_iter: int, cold: bool = False
    ) -> IKResult:
        model, data, fid = self.model, self.data, self.frame_id
        lower, upper, neutral = self.lower, self.upper, self.neutral
        cfg = self.cfg
        tol_m, tol_rad = cfg.tolerance_m, cfg.tolerance_rad
        w_rot = cfg.orientation_weight
        six_d = r_goal is not None
        # No null space to use when the task has as many rows as the arm has joints.
        gain = cfg.posture_gain if self.robot.nq > (6 if six_d else 3) else 0.0
        prev_cost = math.inf
        one_dof = self.robot.nq == 1
        clamp = self._error_clamp
        abort_at = 5 if cold else -1
        eye = self._eye6 if six_d else self._eye3
        best_q, best_cost = q, math.inf
        err_m = err_rad = math.inf
        it = 0
        while True:
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
            if one_dof:
                J = J.reshape(6, 1)  # eigenpy hands a 6x1 matrix back as a vector
            placement = data.oMf[fid]
            e = p_goal - placement.translation
            err_m = math.sqrt(e @ e)
            if six_d:
                e_rot = pin.log3(r_goal @ placement.rotation.T)  # world-frame rotation vector
                err_rad = math.sqrt(e_rot @ e_rot)
                cost = err_m + w_rot * err_rad
            else:
                err_rad = 0.0
                cost = err_m
            if it == 0:
                first_cost = cost
            if cost < best_cost - 1e-9:
                best_q, best_cost, best_it = q, cost, it
            elif it - best_it >= self._patience:
                break  # no progress for a while: the goal is out of reach, keep the closest pose
            if err_m <= tol_m and err_rad <= tol_rad:
                return IKResult(q, True, err_m, err_rad, it)
            if it >= max_iter or (it == abort_at and cost > 0.1 * first_cost):
                break  # (a cold seed that has not cut its error tenfold in 5 iterations rarely converges)
            if cost > 0.5 * prev_cost:
                # Why: damping leaks the posture step into the task (by ~damping/sigma^2); near a singularity
                # that leak stalls convergence short of the tolerance, so the posture yields to the task.
                gain = 0.0
            prev_cost = cost
            it += 1
            size2 = err_m * err_m
            if err_m > clamp:
                # Error clamping (Buss): far goals pull with a bounded error, so the damping below stays
                # moderate and an out-of-reach goal is approached at full speed, not crawled towards.
                e = e * (clamp / err_m)
                size2 = clamp * clamp
            if six_d:
                J[3:] *= w_rot
                e = np.concatenate((e, w_rot * e_rot))
                size2 += (w_rot * err_rad) ** 2
            else:
                J = J[:3]
            # Damping grows with the error (Levenberg-Marquardt style): large steps stay stable far from
            # the goal and near singularities, and vanishes at convergence so the goal is met exactly.
            damping = cfg.damping + self._lm * size2
            if gain:
                posture = gain * (neutral - q)
                np.clip(posture, self._posture_cap_neg, self._posture_cap, out=posture)
                dq = self._step(J, e, posture, damping, eye)
            else:
                # The common warm case inlined (a 6D goal on a 6-joint arm, or no posture left to use).
                posture = self._zeros
                JT = J.T
                JJt = J @ JT
                JJt += damping * eye
                dq = JT @ self._solve_spd(JJt, e)
                step2 = dq @ dq
                if step2 > self._max_step2:
                    dq *= math.sqrt(self._max_step2 / step2)
            q_new = q + dq
            q_clip = np.minimum(np.maximum(q_new, lower), upper)
            outside = q_new - q_clip
            if outside @ outside > 0.0:  # (cheaper than (q_clip != q_new).any() on 6-7 joints)
                keep = outside == 0.0
                # Box constraint: joints that would leave their range are frozen at the bound and the
                # step is recomputed with the others, so the task keeps progressing (no stall at limits).
                if posture is not self._zeros:
                    posture = posture * keep
                dq = self._step(J * keep, e, posture, damping, eye)
                dq = np.where(keep, dq, q_clip - q)
                q_clip = np.minimum(np.maximum(q + dq, lower), upper)
            q = q_clip
        q = best_q
        pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        placement = data.oMf[fid]
        e = p_goal - placement.translation
        err_m = math.sqrt(e @ e)
        err_rad = float(np.linalg.norm(pin.log3(r_goal @ placement.rotation.T))) if six_d else 0.0
        return IKResult(q, err_m <= tol_m and err_rad <= tol_rad, err_m, err_rad, it)

    @staticmethod
    def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
        """x with A x = b for a symmetric positive definite A (JJ^T + damping I)."""
        if _dposv is not None:
            _, x, info = _dposv(A, b)
            if info == 0:
                return x
        return np.linalg.solve(A, b)  # pragma: no cover - no scipy, or A not numerically SPD

    def _step(self, J: np.ndarray, e: np.ndarray, posture: np.ndarray, damping: float, eye: np.ndarray) -> np.ndarray:
        """Damped least-squares step on the task plus the posture step projected in the task null space."""
        JT = J.T
        JJt = J @ JT
        JJt += damping * eye
        # J+ e + (I - J+ J) p  ==  J+ (e - J p) + p: one small solve for task and null-space posture.
        rhs = e - J @ posture if posture is not self._zeros else e
        dq = JT @ self._solve_spd(JJt, rhs)
        if posture is not self._zeros:
            dq += posture
        size2 = dq @ dq
        if size2 > self._max_step2:
            dq *= math.sqrt(self._max_step2 / size2)
        return dq


def _pose_library(robot: Robot, rng: np.random.Generator, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random configurations, their end-effector features (12, N): position, flattened rotation; |position|^2."""
    qs = rng.uniform(robot.lower, robot.upper, size=(size, robot.nq))
    model, data, fid = robot.model, robot.model.createData(), robot.frame_id
    features = np.empty((size, 12))
    for i, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        features[i, :3] = data.oMf[fid].translation
        features[i, 3:] = data.oMf[fid].rotation.reshape(9)
    return qs, np.ascontiguousarray(features.T), np.einsum("ij,ij->i", features[:, :3], features[:, :3])

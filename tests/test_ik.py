"""Robot model loading and IK on real Pinocchio models: the shipped arm and example-robot-data arms."""

import math
import textwrap

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleopd.config import IKConfig
from teleopd.ik import Robot, RobotModelError, Solver
from teleopd.ik.solver import NEAR_LIMIT, NEAREST_SEEDS, SWITCH_ITERATIONS, SWITCH_RANDOM_SEEDS
from teleopd.robots import example_robot

ARMS = ["default", "ur5", "panda", "z1", "xarm7", "so100"]
_cache: dict[str, tuple[Robot, Solver]] = {}


def _load(name):
    if name == "default":
        return Robot.load(None, "tool0")
    try:
        path, ee = example_robot(name)
    except FileNotFoundError as e:
        pytest.skip(str(e))
    return Robot.load(path, ee)


def _arm(name, cfg=None):
    if cfg is not None:
        return _load(name), None
    if name not in _cache:
        robot = _load(name)
        _cache[name] = (robot, Solver(robot))
    return _cache[name]


def _errors(robot, q, p, r=None):
    pos, rot = robot.fk(q)
    return np.linalg.norm(pos - p), (np.linalg.norm(pin.log3(r @ rot.T)) if r is not None else 0.0)


def test_shipped_arm():
    robot = Robot.load(None, "tool0")
    assert robot.joint_names == [f"joint_{i}" for i in range(1, 7)]  # fingers are not on the chain
    assert robot.nq == 6 and not robot.position_only
    np.testing.assert_allclose(robot.lower[2:4], np.radians([19, -160]), atol=1e-6)
    np.testing.assert_allclose(robot.upper[2:4], np.radians([160, 160]), atol=1e-6)
    np.testing.assert_allclose(robot.velocity[0], math.radians(250), atol=1e-6)
    assert "<robot" in robot.urdf_text and "gripper_finger_left_joint" in robot.urdf_text
    assert np.all(robot.neutral > robot.lower) and np.all(robot.neutral < robot.upper)
    pos, rot = robot.fk(np.zeros(6))
    np.testing.assert_allclose(pos, [-0.075, 0, 0.85], atol=1e-12)  # straight up: 280+210+110+100+70+80 mm
    np.testing.assert_allclose(rot, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(
    "name, nq, position_only",
    [("ur5", 6, False), ("panda", 7, False), ("z1", 6, False), ("xarm7", 7, False), ("so100", 5, True)],
)
def test_third_party_arms_load_unchanged(name, nq, position_only):
    robot, _ = _arm(name)
    assert robot.nq == nq and robot.position_only == position_only
    assert len(robot.lower) == len(robot.upper) == len(robot.velocity) == len(robot.neutral) == nq
    assert np.all(robot.velocity > 0) and np.all(robot.lower < robot.upper)
    assert not any("finger" in n or n in ("jointGripper", "gripper") for n in robot.joint_names)


def _write(tmp_path, text):
    path = tmp_path / "arm.urdf"
    path.write_text(textwrap.dedent(text))
    return str(path)


TWO_LINK = """\
    <robot name="two">
      <link name="base"/><link name="a"/><link name="b"/>
      <joint name="j1" type="{kind}"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" velocity="2" effort="1"/></joint>
      <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0.3 0 0"/>
        <axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="0" effort="1"/></joint>
    </robot>
"""


@pytest.mark.parametrize(
    "text, ee, joints, message",
    [
        ("<robot><link name=", "b", None, "not valid XML"),
        ("<model/>", "b", None, "root element is <model>"),
        (TWO_LINK.format(kind="revolute"), "tool0", None, "no frame 'tool0'"),
        (TWO_LINK.format(kind="revolute"), "base", None, "no movable joint"),
        (TWO_LINK.format(kind="revolute"), "b", ["j3"], "joint 'j3' is not on the chain"),
        (TWO_LINK.format(kind="floating"), "b", None, "not a 1-DOF"),
        ('<robot name="x"><joint name="j" type="revolute"><parent link="nowhere"/></joint></robot>', "b", None,
         "Pinocchio cannot build"),
    ],
)  # fmt: skip
def test_unusable_urdfs_are_rejected_with_a_clear_message(tmp_path, text, ee, joints, message):
    with pytest.raises(RobotModelError, match=message):
        Robot.load(_write(tmp_path, text), ee, joints)


def test_missing_file_and_bad_neutral_are_rejected(tmp_path):
    with pytest.raises(RobotModelError, match="cannot read"):
        Robot.load(str(tmp_path / "none.urdf"), "tool0")
    path = _write(tmp_path, TWO_LINK.format(kind="revolute"))
    with pytest.raises(RobotModelError, match="2 joints"):
        Robot.load(path, "b", neutral=[0.0])
    with pytest.raises(RobotModelError, match="outside the joint limits"):
        Robot.load(path, "b", neutral=[0.0, 3.0])


def test_continuous_joint_and_missing_velocity_are_usable(tmp_path):
    robot = Robot.load(_write(tmp_path, TWO_LINK.format(kind="continuous")), "b")
    assert robot.nq == 2 and robot.position_only
    np.testing.assert_allclose([robot.lower[0], robot.upper[0]], [-2 * math.pi, 2 * math.pi])
    assert robot.velocity[1] > 0  # velocity="0" in the URDF: a cautious fallback
    assert Robot.load(_write(tmp_path, TWO_LINK.format(kind="revolute")), "b", ["j2"]).joint_names == ["j2"]


def _random_targets(robot, n, seed):
    rng = np.random.default_rng(seed)
    return [robot.fk(q) for q in rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))]


@pytest.mark.parametrize("name", ARMS)
@pytest.mark.parametrize("six_d", [False, True])
def test_cold_start_reaches_reachable_targets(name, six_d):
    robot, solver = _arm(name)
    for p, r in _random_targets(robot, 40, seed=3):
        res = solver.solve(p, None, r if six_d else None)
        err_m, err_rad = _errors(robot, res.q, p, r if six_d and not robot.position_only else None)
        assert res.reachable, (p, res)
        assert err_m < 1e-3 and err_rad < math.radians(1)
        assert res.error_m == pytest.approx(err_m, abs=1e-9)
        assert np.all(res.q >= robot.lower) and np.all(res.q <= robot.upper)


def _path(robot, frames, speed=0.8, dt=1 / 30):
    a = np.minimum(0.6, 0.45 * (robot.upper - robot.lower))
    c = np.clip(robot.neutral, robot.lower + a + 0.02, robot.upper - a - 0.02)
    phase = np.random.default_rng(1).uniform(0, 2 * np.pi, robot.nq)
    t = np.arange(frames)[:, None] * dt
    return c + a * np.sin(speed / a * t + phase)


@pytest.mark.parametrize("name", ["default", "ur5", "panda", "z1", "xarm7", "so100"])
@pytest.mark.parametrize("six_d", [False, True])
def test_warm_path_is_accurate_continuous_and_does_not_drift(name, six_d):
    robot, solver = _arm(name)
    six_d = six_d and not robot.position_only  # SO-100: 5 joints, position only
    path = _path(robot, 300)
    q = path[0]
    for q_ref in path:
        p, r = robot.fk(q_ref)
        res = solver.solve(p, q, r if six_d else None)
        err_m, err_rad = _errors(robot, res.q, p, r if six_d else None)
        assert res.reachable and err_m < 1e-3 and err_rad < math.radians(1)
        assert np.all(np.abs(res.q - q) <= robot.velocity / 30)  # no jump beyond the velocity limit
        q = res.q
        # Redundant joints stay near the comfortable posture instead of drifting to their limits.
        margin = np.minimum(q - robot.lower, robot.upper - q)
        assert np.all(margin > 0.01)


def _wide_path(robot, frames, seed=1, dt=1 / 30):
    """Every joint a sinusoid about mid-range over 87.5 % of its range, peak speeds 0.42-0.6 rad/s."""
    rng = np.random.default_rng(seed)
    mid, a = 0.5 * (robot.lower + robot.upper), 0.4375 * (robot.upper - robot.lower)
    omega = rng.uniform(0.7, 1.0, robot.nq) * 0.6 / a
    phase = rng.uniform(0, 2 * np.pi, robot.nq)
    return mid + a * np.sin(omega * np.arange(frames)[:, None] * dt + phase)


@pytest.mark.parametrize("name", ["default", "ur5", "z1"])
def test_wide_path_is_tracked_within_tolerance_and_the_velocity_bound(name):
    """A 6D path over most of every joint's range, through singularities: every frame within 1 mm / 1 degree,
    no joint ever moving further in a frame than its velocity limit allows."""
    robot, _ = _arm(name)
    solver = Solver(robot)  # its own: the tracking state must start from this path
    path = _wide_path(robot, 1500)
    q = path[0]
    for q_ref in path:
        p, r = robot.fk(q_ref)
        res = solver.solve(p, q, r, dt=1 / 30)
        err_m, err_rad = _errors(robot, res.q, p, r)
        assert err_m < 1e-3 and err_rad < math.radians(1)
        assert np.all(np.abs(res.q - q) <= robot.velocity / 30 + 1e-12)
        q = res.q


def test_warm_solve_on_a_7dof_arm_stays_on_the_branch_it_starts_on():
    """Panda, 6D: from a posture half a frame's motion away, the warm solution is that posture's neighbour,
    although the same goal has solutions radians away (the ones a cold start finds)."""
    robot, solver = _arm("panda")
    rng = np.random.default_rng(5)
    inner = 0.15 * (robot.upper - robot.lower)
    far = 0
    for _ in range(50):
        q_a = rng.uniform(robot.lower + inner, robot.upper - inner)
        q_b = q_a + rng.uniform(-0.5, 0.5, robot.nq) * robot.velocity / 30
        p, r = robot.fk(q_b)
        res = solver.solve(p, q_a, r, dt=1 / 30)
        assert res.reachable and np.max(np.abs(res.q - q_b)) < 0.1
        far += np.max(np.abs(solver.solve(p, None, r).q - q_b)) > 0.5
    assert far > 10  # the goals do have other branches


@pytest.mark.parametrize("name, six_d", [("panda", True), ("z1", False)])
def test_a_goal_that_holds_still_leaves_a_redundant_arm_still(name, six_d):
    """Redundant tasks: once converged, solving the same goal again from the last solution moves no joint
    (the null space is not used to pull toward a posture while the user holds still)."""
    robot, _ = _arm(name)
    solver = Solver(robot)
    q_ref = robot.neutral + 0.3 * (robot.upper - robot.neutral)  # well away from mid-range
    p, r = robot.fk(q_ref)
    q = solver.solve(p, q_ref - 0.02, r if six_d else None).q
    for _ in range(30):
        res = solver.solve(p, q, r if six_d else None, dt=1 / 30)
        assert res.reachable
        np.testing.assert_array_equal(res.q, q)
        q = res.q


def test_limit_weighting_and_posture_act_only_near_a_limit():
    """Redundant arm: within NEAR_LIMIT of mid-range on every joint the step is the plain one (no weights, no
    posture); once a joint is further out, it is the one made expensive to move and pulled back toward mid-range."""
    robot, _ = _arm("panda")
    solver = Solver(robot)
    mid, half = 0.5 * (robot.upper + robot.lower), 0.5 * (robot.upper - robot.lower)
    assert solver._limits(mid + 0.9 * NEAR_LIMIT * half) == (None, None)
    q = mid + 0.1 * half
    q[3] = mid[3] + 0.9 * half[3]
    weight, posture = solver._limits(q)
    assert weight[3] < 0.5 * np.delete(weight, 3).min()
    assert posture[3] < 0 and np.abs(posture[3]) > 10 * np.abs(np.delete(posture, 3)).max()


def test_reset_starts_tracking_from_a_measured_posture():
    """reset(q) then track(): the solution continues from q (not from the neutral posture), and track goes on
    from its own last solution."""
    robot = _load("ur5")
    solver = Solver(robot)
    q_measured = robot.neutral + np.array([0.8, -0.4, 0.5, 0.3, -0.6, 0.9])
    p, r = robot.fk(q_measured + 0.01)
    solver.reset(q_measured)
    first = solver.track(p, r)
    assert first.reachable and np.max(np.abs(first.q - q_measured)) < 0.05
    p2, r2 = robot.fk(q_measured + 0.02)
    second = solver.track(p2, r2)
    assert second.reachable and np.max(np.abs(second.q - first.q)) < 0.05
    assert solver.q is second.q


def test_reset_refuses_a_posture_it_cannot_start_from():
    """A NaN or wrongly sized joint vector is refused with a message naming the problem."""
    solver = Solver(_load("default"))
    with pytest.raises(ValueError, match="6 finite joint positions"):
        solver.reset(np.array([0.0, 0.1, np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="6 finite joint positions"):
        solver.reset(np.zeros(5))


def test_dt_bounds_each_joint_step_and_a_far_goal_is_reached_over_frames():
    """solve(..., dt): no joint moves more than velocity x dt; a goal 0.5 rad away on every joint is reached
    by tracking over several frames, not in one jump."""
    robot = _load("default")
    solver = Solver(robot)
    q = robot.neutral.copy()
    p, r = robot.fk(q + 0.5)
    frames = 0
    while frames < 60:
        res = solver.solve(p, q, r, dt=1 / 30)
        frames += 1
        assert np.all(np.abs(res.q - q) <= robot.velocity / 30 + 1e-12)
        q = res.q
        if res.reachable:
            break
    assert res.reachable and frames > 2


@pytest.mark.parametrize("name", ["default", "ur5", "so100"])
def test_unreachable_target_gives_the_closest_pose(name):
    robot, solver = _arm(name)
    far = np.array([3.0, 1.0, 0.5])
    for q_warm in (None, robot.neutral):
        res = solver.solve(far, q_warm)
        assert not res.reachable
        err_m, _ = _errors(robot, res.q, far)
        assert res.error_m == pytest.approx(err_m, abs=1e-9) and err_m > 2.0
        # Closest: the arm stretches towards the target; no random pose is noticeably closer.
        best_random = min(np.linalg.norm(robot.fk(q)[0] - far) for q in _random_targets_q(robot, 500))
        assert err_m <= best_random + 1e-3


def _random_targets_q(robot, n):
    return np.random.default_rng(9).uniform(robot.lower, robot.upper, size=(n, robot.nq))


def test_orientation_down_from_config_and_position_only_arms_ignore_rotation():
    robot, _ = _arm("default")
    solver = Solver(robot, IKConfig(orientation="down"))
    res = solver.solve(np.array([0.3, 0.1, 0.15]), robot.neutral)
    assert res.reachable
    _, rot = robot.fk(res.q)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=0.01)  # tool z axis points down
    so100, so_solver = _arm("so100")
    p, _ = so100.fk(so100.neutral + 0.1)
    res = so_solver.solve(p, so100.neutral, np.eye(3))
    assert res.reachable and res.error_rad == 0.0


positions = st.tuples(*(st.floats(-2.0, 2.0),) * 3)


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["default", "ur5", "panda", "z1", "so100"]),
    positions,
    st.one_of(st.none(), st.lists(st.one_of(st.floats(-10.0, 10.0), st.just(math.nan)), min_size=7, max_size=7)),
    st.booleans(),
    st.one_of(st.none(), st.floats(0.0, 0.2)),
)
def test_solutions_never_leave_the_joint_limits(name, target, warm, six_d, dt):
    robot, solver = _arm(name)
    q_warm = None if warm is None else np.array(warm[: robot.nq])
    res = solver.solve(np.array(target), q_warm, np.diag([1.0, -1.0, -1.0]) if six_d else None, dt=dt)
    assert np.all(np.isfinite(res.q))
    assert np.all(res.q >= robot.lower) and np.all(res.q <= robot.upper)
    err_m, _ = _errors(robot, res.q, np.array(target))
    assert res.error_m == pytest.approx(err_m, abs=1e-9)
    assert res.reachable == (res.error_m <= solver.cfg.tolerance_m and res.error_rad <= solver.cfg.tolerance_rad)


def test_non_finite_target_is_refused():
    _, solver = _arm("default")
    with pytest.raises(ValueError, match="not finite"):
        solver.solve(np.array([np.nan, 0, 0]))


def test_robot_from_config_section():
    from teleopd.config import RobotConfig

    robot = Robot.from_config(RobotConfig(joints=["joint_1", "joint_2", "joint_3"], neutral=[0.0, 0.3, 1.5]))
    assert robot.joint_names == ["joint_1", "joint_2", "joint_3"] and robot.position_only
    np.testing.assert_allclose(robot.neutral, [0.0, 0.3, 1.5])
    res = Solver(robot).solve(robot.fk([0.2, 0.4, 1.2])[0], robot.neutral)
    assert res.reachable  # the locked wrist stays at its reference posture


def _around_the_base(robot, frames, degrees):
    """Goals circling the base from azimuth 140 deg, `degrees` further over the first 60 frames, then holding."""
    q_start = robot.neutral.copy()
    q_start[0] = math.radians(140)
    p0, _ = robot.fk(q_start)
    radius, azimuth = math.hypot(p0[0], p0[1]), math.atan2(p0[1], p0[0])
    goals = []
    for k in range(frames):
        a = azimuth + math.radians(degrees * min(k, 60) / 60)
        goals.append(np.array([radius * math.cos(a), radius * math.sin(a), p0[2]]))
    return q_start, goals


@pytest.mark.parametrize("branch_switch", [True, False])
def test_tracking_stuck_at_a_joint_limit_moves_over_to_another_solution(branch_switch):
    """Shipped arm, position goal circling the base past its 160 deg limit: with branch_switch the arm moves
    over to a solution reaching round the other way, within the velocity limit on every frame, and tracks
    again; without, it stays stuck at the limit, never jumping either."""
    robot = _load("default")
    solver = Solver(robot, IKConfig(branch_switch=branch_switch))
    q, goals = _around_the_base(robot, 150, 60)
    reached = []
    for p in goals:
        res = solver.solve(p, q, None, dt=1 / 30)
        assert np.all(np.abs(res.q - q) <= robot.velocity / 30 + 1e-12)
        assert np.all(res.q >= robot.lower) and np.all(res.q <= robot.upper)
        err_m, _ = _errors(robot, res.q, p)
        assert res.error_m == pytest.approx(err_m, abs=1e-9)
        reached.append(res.reachable)
        q = res.q
    if branch_switch:
        assert solver.switches >= 1 and all(reached[-30:])
    else:
        assert solver.switches == 0 and not any(reached[-30:])
        assert robot.upper[0] - q[0] < 0.05  # waiting at the base joint's limit


def test_without_dt_a_stuck_solve_returns_the_other_solution_at_once():
    """The same goal without `dt` (the caller's limiter bounds the motion): the warm solve that is stuck at the
    limit returns a solution on the other branch, reachable, in one call."""
    robot = _load("default")
    solver = Solver(robot)
    q, goals = _around_the_base(robot, 61, 60)
    for p in goals:
        q = solver.solve(p, q, None, dt=1 / 30).q
    res = solver.solve(goals[-1], q)
    assert res.reachable and solver.switches >= 1
    assert np.max(np.abs(res.q - q)) > 0.5  # another branch, not a step along this one


def test_an_out_of_reach_goal_does_not_switch_branches():
    """A goal beyond the arm's reach, held for many frames: tracking stretches toward it and never moves over
    to another solution (there is none)."""
    robot = _load("ur5")
    solver = Solver(robot)
    q = robot.neutral.copy()
    far = np.array([2.0, 0.5, 0.4])
    for _ in range(40):
        res = solver.solve(far, q, None, dt=1 / 30)
        assert not res.reachable
        q = res.q
    assert solver.switches == 0
    best_random = min(np.linalg.norm(robot.fk(q)[0] - far) for q in _random_targets_q(robot, 500))
    assert res.error_m <= best_random + 0.05  # stretched toward it (the limit weighting holds back a few cm)


@pytest.mark.parametrize("dt", [None, 1 / 30])
def test_the_search_for_another_solution_is_spread_over_frames_and_backs_off(dt):
    """Shipped arm, a goal below the base out of its workspace but within the bound that skips the search: no
    solve spends more than SWITCH_ITERATIONS (and one more descent) on the search, the search does run, and
    while the goal stays there the failed searches come further and further apart."""
    robot = _load("default")
    solver = Solver(robot)
    goal = np.array([0.0, 0.0, -1.05 * math.sqrt(float(solver._library[2].max()))])
    assert goal @ goal < solver._far2 and not solver.solve(goal, None).reachable
    descend, searched, seeds = solver._descend, [], []

    def counted(*args, **kwargs):
        result = descend(*args, **kwargs)
        if kwargs.get("cold", False):  # (the search's descents: the others are warm)
            searched[-1] += result.iterations + 1
            seeds[-1] += 1
        return result

    solver._descend = counted
    q = robot.neutral.copy()
    for _ in range(300):
        searched.append(0)
        seeds.append(0)
        res = solver.solve(goal, q, None, dt=dt)
        assert not res.reachable
        q = res.q
    assert max(searched) < SWITCH_ITERATIONS + solver.cfg.max_iterations + 1
    searches = sum(seeds) / (NEAREST_SEEDS + SWITCH_RANDOM_SEEDS)
    assert 3 <= searches <= 5  # every 15 frames it would be 14 (backing off: waits of 15, 30, 60, 120)
    assert solver.switches == 0


def test_wide_position_path_on_a_6dof_arm_is_mostly_tracked_within_the_velocity_bound():
    """Z1, position goals over 87.5 % of every joint's range (3 redundant joints): no frame moves a joint
    faster than its limit, and branch switching keeps tracking far ahead of waiting at a limit."""
    robot = _load("z1")
    path = _wide_path(robot, 1500)
    ok = {}
    for branch_switch in (True, False):
        solver = Solver(robot, IKConfig(branch_switch=branch_switch))
        q, hits = path[0], 0
        for q_ref in path:
            p, _ = robot.fk(q_ref)
            res = solver.solve(p, q, None, dt=1 / 30)
            assert np.all(np.abs(res.q - q) <= robot.velocity / 30 + 1e-12)
            hits += _errors(robot, res.q, p)[0] < 1e-3
            q = res.q
        ok[branch_switch] = hits / len(path)
    assert ok[True] > 0.9 and ok[True] > ok[False] + 0.05


@pytest.mark.parametrize("name, six_d", [("ur5", True), ("panda", True), ("z1", False)])
def test_the_tracking_fast_path_takes_the_descents_steps(name, six_d):
    """`_quick` (the tracking solve without the descent's bookkeeping), not aiming off, lands where `_descend`
    lands from the same start whenever it returns a result within the bounds: the same steps."""
    robot, _ = _arm(name)
    solver = Solver(robot)
    rng = np.random.default_rng(11)
    inner = 0.1 * (robot.upper - robot.lower)
    compared = 0
    for _ in range(60):
        q0 = rng.uniform(robot.lower + inner, robot.upper - inner)
        p, r = robot.fk(q0 + rng.uniform(-0.5, 0.5, robot.nq) * robot.velocity / 30)
        r = r if six_d else None
        redundant = robot.nq > (6 if six_d else 3)
        solver._aim = None
        quick = solver._quick(q0, q0, p, r, None, redundant)
        if quick is None or not quick.reachable:
            continue
        full = solver._descend(q0, p, r, solver.cfg.max_iterations)
        assert full.reachable and full.iterations == quick.iterations
        np.testing.assert_allclose(quick.q, full.q, rtol=0, atol=1e-12)  # (position goals: Python floats)
        compared += 1
    assert compared > 40


@pytest.mark.parametrize("name, six_d, predicted", [("default", True, True), ("panda", False, False)])
def test_tracking_a_smooth_path_evaluates_one_jacobian_per_step(name, six_d, predicted):
    """Tracking a smooth path: each frame evaluates the Jacobian once per step it takes, plus once at the
    predicted start where the last motion carries on (non-redundant tasks); the start's otherwise comes from the
    last solve. Most frames need at most one step."""
    robot, _ = _arm(name)
    solver = Solver(robot)
    evaluations = []
    evaluate = solver._evaluate

    def counted(q):
        evaluations[-1] += 1
        return evaluate(q)

    solver._evaluate = counted
    path = _path(robot, 300)
    q = path[0]
    steps = []
    for q_ref in path:
        p, r = robot.fk(q_ref)
        evaluations.append(0)
        res = solver.solve(p, q, r if six_d else None, dt=1 / 30)
        assert res.reachable
        steps.append(res.iterations)
        q = res.q
    for n_eval, n_steps in list(zip(evaluations, steps))[2:]:  # (from the third frame: a motion to carry on)
        assert n_eval == n_steps + (1 if predicted else 0)
    assert np.mean(np.array(steps) <= 1) > 0.5


def test_aiming_off_makes_one_step_per_frame_on_a_smooth_position_path():
    """UR5, position goals about the neutral posture: one damped least-squares step from the last solution leaves
    about the tolerance (the kinematics' curvature), so half the frames took a second step; aiming the first step
    off by the last frame's residual lands nearly every frame in one, without moving the solutions off the goal."""
    robot, _ = _arm("ur5")
    path = _path(robot, 300)
    one_step = {}
    for aim in (True, False):
        solver = Solver(robot)
        q, steps = path[0], []
        for q_ref in path:
            p, _ = robot.fk(q_ref)
            if not aim:
                solver._aim = None
            res = solver.solve(p, q, None, dt=1 / 30)
            assert res.reachable and _errors(robot, res.q, p)[0] <= solver.cfg.tolerance_m
            steps.append(res.iterations)
            q = res.q
        one_step[aim] = np.mean(np.array(steps[1:]) <= 1)
    assert one_step[True] > 0.95 and one_step[False] < 0.8


def test_a_goal_in_and_out_of_reach_does_not_restart_the_search_every_time():
    """Shipped arm, no dt (as the daemon solves): the goal at the edge of the workspace, a few frames just beyond
    it and one back within, over and over. A frame within reach neither drops the search under way nor ends the
    wait after a failed one, so the searches stay as few as for a goal held beyond reach; and a descent on the
    goal beyond reach gives up once it stops making progress instead of creeping toward it for the whole budget."""
    robot = _load("default")
    solver = Solver(robot)
    # (at the base's height the arm reaches 0.512 m out)
    inside, beyond = np.array([0.49, 0.0, 0.0]), np.array([0.525, 0.0, 0.0])
    assert not solver.solve(beyond, None).reachable and solver.solve(inside, None).reachable
    descend, seeds, warm = solver._descend, [], []

    def counted(*args, **kwargs):
        result = descend(*args, **kwargs)
        (seeds if kwargs.get("cold", False) else warm).append(result.iterations)
        return result

    solver._descend = counted
    q, reached = solver.solve(inside, None).q, 0
    for frame in range(300):
        res = solver.solve(inside if frame % 5 == 4 else beyond, q)
        reached += res.reachable
        q = res.q
    assert reached == 60
    assert len(seeds) <= 6 * (NEAREST_SEEDS + SWITCH_RANDOM_SEEDS)  # (waits of 15, 30, 60, 120 frames; 60 episodes)
    assert np.median(warm) <= 6


@pytest.mark.parametrize("dt, caller_searches", [(None, True), (1 / 30, True), (None, False)])
def test_a_deferred_search_runs_in_search_and_moves_over_as_an_inline_one(dt, caller_searches):
    """With defer_search (the daemon's arm stage) no solve spends an iteration on the search for another solution
    while the caller runs `search()` after each: the goal circling past the base joint's limit is tracked again
    on the other branch all the same. A caller that never runs it gets the search from the next solve instead."""
    robot = _load("default")
    solver = Solver(robot)
    solver.defer_search = True
    descend, solving, in_solve = solver._descend, [False], [0]

    def counted(*args, **kwargs):
        result = descend(*args, **kwargs)
        if kwargs.get("cold", False) and solving[0]:  # (the search's descents, within a solve)
            in_solve[0] += result.iterations + 1
        return result

    solver._descend = counted
    q, goals = _around_the_base(robot, 150, 60)
    reached = []
    for p in goals:
        solving[0] = True
        res = solver.solve(p, q, None, dt=dt)
        solving[0] = False
        reached.append(res.reachable)
        q = res.q
        if caller_searches:
            solver.search()
    assert solver.switches >= 1 and all(reached[-30:])
    assert (in_solve[0] == 0) == caller_searches

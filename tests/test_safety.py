"""Motion limiter on the shipped arm: limits never violated, lag, glitches, hold and smooth resume."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from teleopd.config import SafetyConfig
from teleopd.ik import Robot
from teleopd.safety import MotionLimiter, select_body

ROBOT = Robot.load(None, "tool0")
DT = 1 / 30


def _limiter(**kw):
    return MotionLimiter(ROBOT, SafetyConfig(**kw))


def _check_step(prev, cmd, lim, dt):
    assert np.all(np.isfinite(cmd.q)) and np.all(np.isfinite(cmd.qd))
    assert np.all(cmd.q >= lim.lower) and np.all(cmd.q <= lim.upper)
    assert np.all(np.abs(cmd.qd) <= lim.max_velocity + 1e-9)
    if dt > 0:
        assert np.all(np.abs(cmd.q - prev.q) <= lim.max_velocity * min(dt, 0.1) + 1e-9)
        assert np.all(np.abs(cmd.qd - prev.qd) <= lim.max_acceleration * min(dt, 0.1) + 1e-6)


goal_values = st.one_of(st.floats(-10, 10), st.just(math.nan))
frames = st.tuples(
    st.floats(0.0, 0.25),  # time since the previous step
    st.one_of(st.none(), st.lists(goal_values, min_size=6, max_size=6)),
    st.sampled_from([None, "tracking", "tracking", "tracking", "no_user", "paused"]),
    st.one_of(st.none(), st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(frames, min_size=1, max_size=80), st.floats(0.1, 1.0), st.floats(1.0, 50.0))
# Found by hypothesis: a long frame towards a goal near a joint limit, then hold (braking must be
# discrete-time correct); and a step 60 ns after another (roundoff must not exceed the velocity limit).
@example([(0.25, [0.0, 0.0, 0.0, 0.0, 2.0, 0.0], "tracking", None), (0.125, None, None, None),
          (0.0625, None, None, None), (0.25, None, None, None), (0.25, None, None, None)], 1.0, 11.0)
@example([(0.25, [0.0] * 6, "tracking", None), (5.960464477539063e-08, None, None, None)], 0.18753676890344187, 9.0)
@example([(0.0, [0.0] * 6, "tracking", None), (5.960464477539063e-08, None, None, None), (0.0625, None, None, None)],
         0.25, 14.0)  # fmt: skip
def test_output_always_within_position_velocity_and_acceleration_limits(seq, vscale, accel):
    lim = _limiter(velocity_scale=vscale, max_acceleration=accel)
    now = 0.0
    prev = lim.step(now)
    for gap, goal, hint, hand in seq:
        now += gap
        cmd = lim.step(now, None if goal is None else np.array(goal), hint, hand)
        _check_step(prev, cmd, lim, gap)
        prev = cmd


def test_steady_speed_lag_is_at_most_one_frame():
    lim = _limiter(max_acceleration=20.0)
    speed = 0.3  # rad/s on every joint, well under the velocity limits; stays inside the joint ranges
    start = ROBOT.neutral - 0.3
    lags = []
    for k in range(90):
        goal = start + speed * k * DT
        cmd = lim.step(k * DT, goal, "tracking")
        if k > 60:
            lags.append(np.max((goal - cmd.q) / (speed * DT)))
    assert max(lags) <= 1.0 + 1e-6
    np.testing.assert_allclose(cmd.qd, speed, atol=1e-6)


def test_no_smoothing_follows_a_slow_goal_exactly():
    lim = _limiter(smoothing_frames=0.0, max_acceleration=20.0)
    for k in range(60):
        goal = ROBOT.neutral + 0.3 * k * DT
        cmd = lim.step(k * DT, goal, "tracking")
    np.testing.assert_allclose(cmd.q, goal, atol=1e-9)


def test_hold_after_stale_input_then_smooth_resume():
    lim = _limiter(hold_after_ms=200.0)
    t = 0.0
    for k in range(30):  # track a moving goal
        t = k * DT
        prev = lim.step(t, ROBOT.neutral + 0.4 * k * DT, "tracking")
    held_since = None
    for k in range(1, 40):  # the sensor stops; the daemon keeps ticking
        now = t + k * DT
        cmd = lim.step(now)
        _check_step(prev, cmd, lim, DT)
        if now - t <= 0.2 - 1e-9:
            assert cmd.state == "tracking"
        else:
            assert cmd.state == "hold"
            held_since = held_since or now
        prev = cmd
    assert held_since is not None and held_since - t <= 0.2 + DT
    np.testing.assert_array_equal(cmd.qd, 0.0)
    assert lim.step(now + DT).q.tolist() == cmd.q.tolist()  # held positions stay put
    far = np.clip(ROBOT.neutral - 1.0, ROBOT.lower, ROBOT.upper)
    now += DT
    for _ in range(200):  # resume with a far goal: ramps, never jumps
        now += DT
        cmd = lim.step(now, far, "tracking")
        assert cmd.state == "tracking"
        _check_step(prev, cmd, lim, DT)
        prev = cmd
    np.testing.assert_allclose(cmd.q, far, atol=1e-6)


def test_pause_and_no_user_brake_and_keep_position():
    for hint in ("paused", "no_user"):
        lim = _limiter()
        for k in range(20):
            prev = lim.step(k * DT, ROBOT.neutral + 0.5 * k * DT, "tracking")
        for k in range(20, 80):
            cmd = lim.step(k * DT, ROBOT.neutral + 0.5 * k * DT, hint)  # goals are ignored
            assert cmd.state == hint
            _check_step(prev, cmd, lim, DT)
            prev = cmd
        np.testing.assert_array_equal(cmd.qd, 0.0)


def test_hand_glitch_is_held_and_a_real_move_is_followed():
    lim = _limiter()
    hand = np.array([0.2, 0.0, 2.0])
    for k in range(40):
        cmd = lim.step(k * DT, ROBOT.neutral, "tracking", hand)
    cmd = lim.step(40 * DT, ROBOT.neutral + 0.5, "tracking", hand + [0.6, 0, 0])  # one-frame jump
    assert lim.glitches == 1
    np.testing.assert_allclose(cmd.q, ROBOT.neutral, atol=1e-9)
    cmd = lim.step(41 * DT, ROBOT.neutral, "tracking", hand)  # back: never followed
    np.testing.assert_allclose(cmd.q, ROBOT.neutral, atol=1e-9)
    moved = hand + [0.6, 0, 0]
    for k in range(42, 45):  # the hand really is over there now
        cmd = lim.step(k * DT, ROBOT.neutral + 0.2, "tracking", moved)
    assert np.all(cmd.q > ROBOT.neutral)


def test_unknown_override_joint_is_rejected():
    with pytest.raises(ValueError, match="unknown joint 'elbow'"):
        _limiter(max_velocity={"elbow": 1.0})


def test_overrides_apply_per_joint():
    lim = _limiter(max_velocity={"joint_1": 0.1}, acceleration={"joint_2": 1.0}, velocity_scale=0.5)
    assert lim.max_velocity[0] == 0.1
    assert lim.max_velocity[1] == pytest.approx(0.5 * ROBOT.velocity[1])
    assert lim.max_acceleration[1] == 1.0 and lim.max_acceleration[0] == 10.0


def _body(body_id, distance):
    return {"body_id": body_id, "joints": {"shoulder_center": [0.0, -0.3, distance]}}


def test_select_body_keeps_the_engaged_user_while_tracked():
    bodies = [_body(3, 3.0), _body(7, 1.5)]
    assert select_body(bodies, 3) == 3  # engaged, even though 7 is closer
    assert select_body(bodies, None) == 7  # nobody engaged: the closest
    assert select_body([_body(7, 1.5)], 3) == 7  # engaged user left: the closest remaining
    assert select_body([], 3) is None
    assert select_body([_body(5, 2.0), _body(2, 2.0)], None) == 2  # tie: lower id
    nan_body = {"body_id": 1, "joints": {"shoulder_center": [math.nan, 0, 0]}}
    assert select_body([nan_body, _body(4, 9.0)], None) == 4


def test_static_skeleton_settles_on_the_mapped_target():
    # mapping -> IK -> limiter, as the daemon chains them: a held pose ends within 1 mm of P_G.
    from teleopd.config import MappingConfig
    from teleopd.ik import Solver
    from teleopd.mapping import hand_goal

    joints = {
        "spine": np.array([0.0, 0.0, 2.0]),
        "shoulder_center": np.array([0.0, -0.35, 2.0]),
        "shoulder_left": np.array([0.18, -0.35, 2.0]),
        "shoulder_right": np.array([-0.18, -0.35, 2.0]),
        "elbow_right": np.array([-0.3, -0.2, 1.85]),
        "hand_right": np.array([-0.25, -0.45, 1.7]),
    }
    target = hand_goal(joints, MappingConfig())
    solver = Solver(ROBOT)
    lim = _limiter()
    q_ik = None
    for k in range(45):
        res = solver.solve(target, q_ik if q_ik is not None else lim.q)
        q_ik = res.q
        cmd = lim.step(k * DT, q_ik, "tracking", joints["hand_right"])
    assert res.reachable
    assert np.linalg.norm(ROBOT.fk(cmd.q)[0] - target) < 1e-3

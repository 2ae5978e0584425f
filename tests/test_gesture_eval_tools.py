"""Online gesture evaluation helpers: the mirrored (left-handed) view of a frame."""

import numpy as np

from eval_gesture_online import mirrored
from teleopd.sim.profiles import profile


def test_a_mirrored_frame_swaps_sides_and_projects_each_joint_to_the_mirrored_pixel():
    """Depth flips left-right; joints swap left/right names and land on pixel width-1-u at the same depth."""
    sensor = profile("realsense_d435")
    depth = np.arange(sensor.height * sensor.width, dtype=np.uint16).reshape(sensor.height, sensor.width)
    joints = {"hand_right": [0.3, -0.2, 2.0], "elbow_left": [-0.25, 0.1, 2.4], "head": [0.05, -0.6, 2.2]}
    flip, mj = mirrored(depth, joints, sensor)
    assert np.array_equal(flip, depth[:, ::-1])
    assert set(mj) == {"hand_left", "elbow_right", "head"}

    def u(p):
        return sensor.fx * p[0] / p[2] + sensor.cx

    for name, p in joints.items():
        q = mj[name.replace("right", "x").replace("left", "right").replace("x", "left")]
        assert np.isclose(u(q), sensor.width - 1 - u(p)) and q[1:] == p[1:]
    assert mirrored(depth, None, sensor)[1] is None


def _row(model, th, acc, per_min, idle=0):
    return {"model": model, "rule": (th, 2, 1.5, 1, 0.0015), "accuracy": acc, "idle_events": idle,
            "teleop_events": round(10 * per_min), "teleop_per_min": per_min}


def test_the_choice_trades_accuracy_against_events_while_operating_only_when_no_rule_meets_a_limit():
    """Within the limits the most accurate wins; with none in them, 2 points of accuracy per event a minute."""
    from choose_gesture_rule import choose

    quiet = _row("W", 0.9, 0.85, 0.1)
    assert choose([quiet, _row("S", 0.9, 0.9, 0.1), _row("S", 0.8, 0.99, 0.1, idle=1)], 0.2)["accuracy"] == 0.9
    noisy, calm = _row("S", 0.9, 0.89, 6.6), _row("W", 0.95, 0.85, 0.6)
    assert choose([noisy, calm], 0.2) is calm  # 0.85 - 0.012 beats 0.89 - 0.132
    assert choose([_row("S", 0.9, 0.96, 3.0), calm], 0.2)["accuracy"] == 0.96  # >= 95 % comes before the trade

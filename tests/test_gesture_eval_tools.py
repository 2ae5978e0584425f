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

"""The Azure Kinect path's CPU registration of depth to colour, from an SDK calibration struct."""

from __future__ import annotations

import numpy as np

from teleopd.sensorhost.k4a import CALIB_COLOR, CALIB_DEPTH, Calibration, Registration


def _calibration(baseline_mm: float) -> Calibration:
    cal = Calibration()
    for cam, (w, h) in ((cal.depth, (160, 120)), (cal.color, (160, 120))):
        cam.resolution_width, cam.resolution_height = w, h
        cam.intrinsics.parameter_count = 14
        for i, v in enumerate([79.5, 59.5, 200.0, 200.0]):
            cam.intrinsics.parameters[i] = v
    for src, dst, sign in ((CALIB_DEPTH, CALIB_COLOR, 1.0), (CALIB_COLOR, CALIB_DEPTH, -1.0)):
        e = cal.extrinsics[src][dst]
        for i in (0, 4, 8):
            e.rotation[i] = 1.0
        e.translation[0] = sign * baseline_mm
    return cal


def test_a_plane_shifts_by_the_baseline_parallax():
    """Depth camera 30 mm left of the colour camera (seen from it), a wall at 2 m: fx·b/z = 3 px of parallax."""
    depth = np.full((120, 160), 2000, np.uint16)
    reg = Registration(_calibration(30.0))(depth)
    assert reg.shape == (120, 160)
    np.testing.assert_array_equal(reg[:, 10:150], 2000)
    assert (reg[:, :3] == 0).all()  # no depth pixel lands there
    zero = Registration(_calibration(0.0))(depth)
    np.testing.assert_array_equal(zero, depth)


def test_the_nearest_reading_wins_where_two_land():
    """A near object and the wall behind it mapping to one colour pixel: the near one is kept."""
    depth = np.full((120, 160), 4000, np.uint16)
    depth[50:70, 70:90] = 1000
    reg = Registration(_calibration(30.0))(depth)
    # The near patch shifts by fx·b/z = 6 px, the wall by 1.5 px; the near object occludes the wall.
    assert (reg[55:65, 77:95] == 1000).all()

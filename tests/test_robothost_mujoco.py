"""The mujoco driver: the shipped URDF in MuJoCo with position servos, gravity and joint limits."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from teleopd.robothost.driver import DriverError  # noqa: E402
from teleopd.robothost.mujoco_sim import MujocoDriver, urdf_for_mujoco  # noqa: E402
from teleopd.robots import default_urdf_path  # noqa: E402

URDF = open(default_urdf_path()).read()


def settle(driver: MujocoDriver, q, seconds: float, gripper=None, dt: float = 0.004):
    q = np.asarray(q, dtype=float)
    for _ in range(int(seconds / dt)):
        driver.cycle(q, np.zeros_like(q), gripper, dt)
    return driver.read()


def test_the_shipped_urdf_loads_with_its_arm_joints_and_gripper():
    """The URDF gets MuJoCo's <compiler> element; the arm joints are the chain to tool0, the fingers the gripper."""
    assert "<compiler" in urdf_for_mujoco(URDF) and "<mujoco>" not in URDF
    driver = MujocoDriver(URDF)
    m = driver.open()
    assert driver.joint_names == [f"joint_{i}" for i in range(1, 7)]
    np.testing.assert_allclose(m.positions, driver.neutral)
    assert m.gripper == pytest.approx(1.0)


def test_servo_holds_a_posture_against_gravity_and_the_load_shows_in_the_efforts():
    """Gravity acts (joint 2 carries the arm's weight: several N m), and the servo holds the posture within 1 mrad."""
    driver = MujocoDriver(URDF)
    driver.open()
    q = driver.neutral.copy()
    m = settle(driver, q, 1.0)
    assert np.abs(m.positions - q).max() < 1e-3
    assert abs(m.efforts[1]) > 2.0, m.efforts


def test_without_gravity_compensation_the_arm_sags_under_its_weight():
    """The same servo without gravity feed-forward settles below the setpoint: gravity is real, not switched off."""
    driver = MujocoDriver(URDF, gravity_compensation=False)
    driver.open()
    q = driver.neutral.copy()
    m = settle(driver, q, 1.5)
    sag = np.abs(m.positions - q)
    assert sag[1] > 0.005, sag  # ~ the weight's torque over kp = 400 N m/rad


def test_joint_limits_hold_even_for_a_setpoint_beyond_them():
    """A setpoint past joint 3's lower limit (0.33 rad) leaves the simulated joint at the limit, not beyond."""
    driver = MujocoDriver(URDF)
    driver.open()
    q = driver.neutral.copy()
    q[2] = -0.5
    m = settle(driver, q, 1.5)
    assert m.positions[2] >= driver.lower[2] - 0.02, m.positions[2]


def test_gripper_closes_and_opens():
    """Gripper opening 0 closes the fingers (measured opening near 0), 1 opens them again."""
    driver = MujocoDriver(URDF)
    driver.open()
    assert settle(driver, driver.neutral, 1.0, gripper=0.0).gripper < 0.05
    assert settle(driver, driver.neutral, 1.0, gripper=1.0).gripper > 0.95


def test_a_urdf_that_does_not_load_is_a_clear_error():
    """Garbage URDF text: DriverError saying it does not load."""
    with pytest.raises(DriverError, match="URDF"):
        MujocoDriver("<robot name='x'><link name='a'/>")

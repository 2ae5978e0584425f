"""Robot descriptions shipped with teleopd."""

from __future__ import annotations

from pathlib import Path

DEFAULT_URDF = Path(__file__).with_name("vp6242.urdf")


def default_urdf_path() -> str:
    """Path of the shipped 6-DOF arm (modelled on the Denso VP-6242) with a parallel gripper."""
    return str(DEFAULT_URDF)

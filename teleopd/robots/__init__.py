"""Robot descriptions: the shipped arm, and third-party arms from the example-robot-data package."""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEFAULT_URDF", "EXAMPLE_ROBOTS", "default_urdf_path", "example_robot"]

DEFAULT_URDF = Path(__file__).with_name("vp6242.urdf")

# name -> (URDF path inside example-robot-data's robots/ folder, end-effector frame)
EXAMPLE_ROBOTS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp"),
    "z1": ("z1_description/urdf/z1.urdf", "gripperStator"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
    "so100": ("so_arm_description/urdf/so100.urdf", "gripper"),
}


def default_urdf_path() -> str:
    """Path of the shipped 6-DOF arm (modelled on the Denso VP-6242) with a parallel gripper."""
    return str(DEFAULT_URDF)


def example_robot(name: str) -> tuple[str, str]:
    """(URDF path, end-effector frame) of an arm from the installed example-robot-data package."""
    import importlib.metadata  # only for third-party arms: ~20 ms of every start otherwise

    relative, ee_frame = EXAMPLE_ROBOTS[name]
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise FileNotFoundError("the example-robot-data package is not installed") from None
    for f in dist.files or ():
        if str(f).endswith("robots/" + relative):
            return str(dist.locate_file(f)), ee_frame
    raise FileNotFoundError(f"example-robot-data has no {relative}")

"""Pipeline stages of one binding: user → arm → hand → gripper → gesture.

The arm runs first so its JointCommand goes out before the CNNs run (each stage's messages are
published as soon as it is done): the command path costs mapping + IK + limits only. What the arm
takes from recognition therefore comes from the frames before: a gesture's action shows in the next
JointCommand, as the contract says, and the gripper follows this frame's hand state.
"""

from __future__ import annotations

import torch

from ..config import BindingConfig
from ..pipeline import Stage


def build_stages(binding: BindingConfig) -> list[Stage]:
    """The stages of one binding; models and the URDF load here, so a bad one fails at start."""
    from .arm import ArmStage, GripperStage
    from .gesture import GestureStage
    from .hand import HandStage
    from .user import UserStage

    # Batch-1 inference per frame: extra intra-op threads only add overhead, and on a busy host their
    # spin-waits turn a 1 ms CNN call into hundreds of milliseconds (measured on the gesture stage).
    torch.set_num_threads(1)
    arm = ArmStage(binding)
    stages: list[Stage] = [UserStage(), arm]
    if binding.hand.enabled:
        stages.append(HandStage(binding))
    stages.append(GripperStage(arm))
    if binding.gesture.enabled:
        stages.append(GestureStage(binding, arm))
    return stages

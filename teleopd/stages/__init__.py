"""Pipeline stages of one binding: user → arm → hand → gripper → gesture.

The arm runs first so its JointCommand goes out before the CNNs run (each stage's messages are
published as soon as it is done): the command path (user, arm) costs mapping + IK + limits only. The
recognition stages after it run in the daemon's recognition worker thread (`recognition_thread`),
so a frame's CNNs never delay the next frame's command. What the arm takes from recognition comes
from earlier frames: a gesture's action shows in the JointCommands made after its GestureEvent, and
the GripperCommand follows its own frame's hand state, with that frame's JointCommand seq and source.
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

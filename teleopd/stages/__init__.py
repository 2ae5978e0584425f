"""Pipeline stages of one binding, in data-flow order: user → hand → gesture → arm."""

from __future__ import annotations

import torch

from ..config import BindingConfig
from ..pipeline import Stage


def build_stages(binding: BindingConfig) -> list[Stage]:
    """The stages of one binding; models and the URDF load here, so a bad one fails at start."""
    from .arm import ArmStage
    from .gesture import GestureStage
    from .hand import HandStage
    from .user import UserStage

    # Batch-1 inference per frame: extra intra-op threads only add overhead, and on a busy host their
    # spin-waits turn a 1 ms CNN call into hundreds of milliseconds (measured on the gesture stage).
    torch.set_num_threads(1)
    stages: list[Stage] = [UserStage()]
    if binding.hand.enabled:
        stages.append(HandStage(binding))
    if binding.gesture.enabled:
        stages.append(GestureStage(binding))
    stages.append(ArmStage(binding))
    return stages

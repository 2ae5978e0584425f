"""Pipeline stages of one binding, in data-flow order: user → hand → gesture → arm."""

from __future__ import annotations

from ..config import BindingConfig
from ..pipeline import Stage


def build_stages(binding: BindingConfig) -> list[Stage]:
    """The stages of one binding; models and the URDF load here, so a bad one fails at start."""
    from .arm import ArmStage
    from .gesture import GestureStage
    from .hand import HandStage
    from .user import UserStage

    stages: list[Stage] = [UserStage()]
    if binding.hand.enabled:
        stages.append(HandStage(binding))
    if binding.gesture.enabled:
        stages.append(GestureStage(binding))
    stages.append(ArmStage(binding))
    return stages

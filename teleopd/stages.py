"""Assembles a binding's stages from its config, in data-flow order."""

from __future__ import annotations

from .config import BindingConfig
from .pipeline import Stage


def build_stages(binding: BindingConfig, prefix: str) -> list[Stage]:
    """The stages of one binding: hand, gesture, arm (mapping → IK → safety)."""
    return []

"""Hand state (paper 1): the depth crop around the skeleton's hand, the open/closed CNN, temporal filters."""

from .architecture import HandNetConfig
from .classifier import HandClassifier, HandModelError, classify_hand
from .crop import HandCrop, crop_hand
from .filters import ConsecutiveFilter, HandFilter, LlrFilter, PerFrameFilter, make_filter

__all__ = [
    "ConsecutiveFilter", "HandClassifier", "HandCrop", "HandFilter", "HandModelError", "HandNet", "HandNetConfig",
    "LlrFilter", "PerFrameFilter", "classify_hand", "crop_hand", "make_filter",
]


def __getattr__(name: str):
    if name == "HandNet":  # the torch model: training and export only, so importing the package needs no torch
        from .model import HandNet

        return HandNet
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Hand state (paper 1): the depth crop around the skeleton's hand, the open/closed CNN, temporal filters."""

from .classifier import HandClassifier, HandModelError, classify_hand
from .crop import HandCrop, crop_hand
from .filters import ConsecutiveFilter, HandFilter, LlrFilter, PerFrameFilter, make_filter
from .model import HandNet, HandNetConfig

__all__ = [
    "ConsecutiveFilter", "HandClassifier", "HandCrop", "HandFilter", "HandModelError", "HandNet", "HandNetConfig",
    "LlrFilter", "PerFrameFilter", "classify_hand", "crop_hand", "make_filter",
]

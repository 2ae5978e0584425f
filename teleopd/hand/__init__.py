"""Hand state (paper 1): the depth crop around the skeleton's hand, the open/closed CNN, temporal filters."""

from importlib import import_module

# Names resolve on first use, so importing one light module (teleopd.hand.settings, in the daemon before READY)
# loads neither OpenCV nor the inference runtime, and the torch model (HandNet) only for training and export.
_WHERE = {
    "HandNetConfig": "architecture", "HandClassifier": "classifier", "HandModelError": "classifier",
    "classify_hand": "classifier", "HandCrop": "crop", "crop_hand": "crop", "ConsecutiveFilter": "filters",
    "HandFilter": "filters", "LlrFilter": "filters", "PerFrameFilter": "filters", "make_filter": "filters",
    "HandNet": "model",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

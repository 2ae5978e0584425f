"""Dynamic gesture recognition (paper 2): motion images, multi-channel CNN, online recognizer."""

from .motion import BodyBox, MotionImager, body_box, body_crop, motion_image
from .network import ArchitectureError, GestureNet
from .recognizer import GestureRecognizer, GestureResult

__all__ = [
    "MCCNN", "ArchitectureError", "BodyBox", "GestureNet", "GestureRecognizer", "GestureResult", "MotionImager",
    "body_box", "body_crop", "motion_image",
]


def __getattr__(name: str):
    if name == "MCCNN":  # the torch model: training and export only, so importing the package needs no torch
        from .model import MCCNN

        return MCCNN
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

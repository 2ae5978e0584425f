"""Dynamic gesture recognition (paper 2): motion images, multi-channel CNN, online recognizer."""

from .model import MCCNN, ArchitectureError
from .motion import BodyBox, MotionImager, body_box, body_crop, motion_image
from .recognizer import GestureRecognizer, GestureResult

__all__ = [
    "MCCNN", "ArchitectureError", "BodyBox", "GestureRecognizer", "GestureResult", "MotionImager", "body_box",
    "body_crop", "motion_image",
]

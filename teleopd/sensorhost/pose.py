"""Skeleton sources: the device's own body tracker where installed, else MediaPipe Pose on the colour stream."""

from __future__ import annotations

import ctypes.util
import importlib.util

import numpy as np

from .lifting import Landmarks

__all__ = ["device_body_trackers", "ColorPose", "POSE_MODEL"]

POSE_MODEL = "mediapipe pose_landmark_full (model_complexity=1, bundled in the wheel)"


def device_body_trackers() -> dict[str, str]:
    """Which device body trackers this host has: name -> what was found (empty when none)."""
    found = {}
    if ctypes.util.find_library("k4abt") and importlib.util.find_spec("pykinect_azure"):
        found["k4abt"] = "Azure Kinect Body Tracking SDK (libk4abt) with pykinect-azure"
    if ctypes.util.find_library("NiTE2"):
        found["nite2"] = "NiTE2"
    return found


class ColorPose:
    """MediaPipe Pose (the full landmark model, the one its wheel bundles) on RGB images.

    video=True tracks across frames (the detector runs only when tracking is lost); False treats
    every image on its own, for stills.
    """

    def __init__(self, video: bool = True):
        try:
            from mediapipe.python.solutions import pose as mp_pose
        except ImportError as e:  # the sensor-pose extra is not installed
            raise RuntimeError(f"colour pose needs mediapipe: pip install 'teleopd[sensor-pose]' ({e})") from None
        # model_complexity=1 is the only one shipped in the wheel; 0 and 2 would be downloaded.
        self._pose = mp_pose.Pose(static_image_mode=not video, model_complexity=1, smooth_landmarks=video,
                                  enable_segmentation=False, min_detection_confidence=0.5,
                                  min_tracking_confidence=0.5)

    def landmarks(self, rgb: np.ndarray) -> Landmarks | None:
        """One person's landmarks in pixels, or None when nobody is found."""
        result = self._pose.process(np.ascontiguousarray(rgb))
        if result.pose_landmarks is None:
            return None
        h, w = rgb.shape[:2]
        lm = result.pose_landmarks.landmark
        xy = np.array([[p.x * w, p.y * h] for p in lm])
        vis = np.array([p.visibility for p in lm])
        return Landmarks(xy, vis)

    def close(self) -> None:
        self._pose.close()

"""Real sensor hosts: depth cameras and their recordings published as DepthFrame + SkeletonFrame."""

from .capture import Capture, DeviceLost, DeviceNotFound, RecordingError

__all__ = ["Capture", "DeviceLost", "DeviceNotFound", "RecordingError"]

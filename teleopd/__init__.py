"""teleopd: glove-free robot-arm teleoperation from body tracking, over Zenoh."""

__version__ = "0.1.0"

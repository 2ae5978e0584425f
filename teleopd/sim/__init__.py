"""Synthetic depth sensors (Kinect v1 by default; profiles.py for others): articulated people and scenes ray-cast into noisy depth, skeletons and truth.

    rng = np.random.default_rng(0)
    sensor = Sensor()
    subject = Subject.sample(rng, subject_id=0)
    scene = Scene(people=[Person(subject, Pose(z=2.0))])
    frame = render_frame(scene, sensor, rng, skeleton=SkeletonModel(rng))
    frame.depth  # (480, 640) uint16 mm, 0 = no reading
    frame.bodies  # [{"body_id": 1, "joints": {"hand_right": [x, y, z], ...}}]
    frame.joints  # true joints per person

Frames: the optical frame (x right, y down, z forward, metres); a user facing the camera has their
right hand on the image's left. See body.py for the body frame and noise.py for the sensor model.
"""

from ..messages import JOINT_NAMES
from .body import ArmPose, Pose, Subject, relaxed_arm
from .hand import HAND_POSES, HandDims, HandPose
from .scene import Background, Frame, Person, Scene, render_frame
from .profiles import PROFILES, profile
from .sensor import Sensor
from .skeleton import SkeletonModel, SkeletonParams

__all__ = [
    "JOINT_NAMES", "ArmPose", "Pose", "Subject", "relaxed_arm", "HAND_POSES", "HandDims", "HandPose",
    "Background", "Frame", "Person", "Scene", "render_frame", "PROFILES", "profile", "Sensor", "SkeletonModel", "SkeletonParams",
]

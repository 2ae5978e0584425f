"""The colour pose model on a real photograph (scikit-image's astronaut): head, shoulders, hands land on her."""

from __future__ import annotations

import numpy as np
import pytest
from skimage import data

from teleopd.sensorhost.pose import ColorPose

# Marked by eye on the 512x512 photograph (pixels, x right, y down), with the tolerance each must
# meet. The subject faces the camera, so her right side is image-left. Her right hand (purple cuff,
# white glove) is at the bottom edge; her left hand is hidden behind the helmet she holds.
MARKS = {
    "nose": ((0,), (224, 128), 20),
    "right_shoulder": ((12,), (105, 245), 35),
    "left_shoulder": ((11,), (325, 250), 35),
    "right_hand": ((16, 18, 20), (160, 490), 45),
}
HIDDEN = (15, 17, 19)  # the left wrist and hand landmarks: behind the helmet


@pytest.fixture(scope="module")
def landmarks():
    pose = ColorPose(video=False)
    try:
        lm = pose.landmarks(data.astronaut())
    finally:
        pose.close()
    assert lm is not None, "no person found in the astronaut photograph"
    return lm


@pytest.mark.parametrize("part", list(MARKS))
def test_landmark_lands_on_the_person(landmarks, part):
    """Each checked landmark lies within its tolerance of the hand-marked point."""
    idx, mark, tol = MARKS[part]
    xy = landmarks.xy[list(idx)].mean(axis=0)
    err = float(np.hypot(*(xy - mark)))
    print(f"{part}: {xy.round(1)} vs marked {mark}: {err:.1f} px")
    assert err < tol


def test_left_and_right_are_the_persons_own(landmarks):
    """Her left shoulder is on the image's right (the photograph faces the camera)."""
    assert landmarks.xy[11, 0] > landmarks.xy[12, 0]
    assert landmarks.visibility[[0, 11, 12]].min() > 0.9


def test_hidden_hand_is_marked_unseen(landmarks):
    """The hand behind the helmet gets a low visibility, so its joint is published with low confidence."""
    assert landmarks.visibility[list(HIDDEN)].max() < 0.5

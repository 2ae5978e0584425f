"""User stage: who controls the arm, and what a withheld (implausible) body does to that."""

from __future__ import annotations

import numpy as np

from teleopd.pipeline import Frame
from teleopd.stages.user import UserStage


def _frame(distances: dict[int, float], withheld: frozenset[int] = frozenset()) -> Frame:
    bodies = {i: {"shoulder_center": np.array([0.0, 0.0, d])} for i, d in distances.items()}
    return Frame(sensor_id="kinect0", seq=1, stamp_ns=0, recv_ns=0, now_s=0.0, bodies=bodies, withheld=withheld)


def test_withheld_operator_holds_instead_of_handing_over():
    """The engaged body is implausible for a frame: nobody controls it, and control does not pass to a bystander."""
    stage = UserStage()
    first = _frame({3: 2.0, 7: 2.5})
    stage.run(first)
    assert first.body_id == 3
    glitch = _frame({7: 2.5}, withheld=frozenset({3}))
    stage.run(glitch)
    assert glitch.body_id is None and stage.engaged == 3
    back = _frame({3: 2.0, 7: 2.5})
    stage.run(back)
    assert back.body_id == 3


def test_withheld_bystander_changes_nothing():
    """A bystander's implausible body leaves the engaged operator in control."""
    stage = UserStage()
    stage.run(_frame({3: 2.0}))
    frame = _frame({3: 2.0}, withheld=frozenset({7}))
    stage.run(frame)
    assert frame.body_id == 3


def test_operator_gone_passes_control_to_the_closest():
    """Not withheld but gone from the frame: the closest remaining body takes over, as before."""
    stage = UserStage()
    stage.run(_frame({3: 2.0, 7: 2.5}))
    frame = _frame({7: 2.5})
    stage.run(frame)
    assert frame.body_id == 7


def _sure(frame: Frame, body_id: int, hand: float) -> Frame:
    frame.confidence[body_id] = {"hand_right": hand, "shoulder_center": 0.9}
    return frame


def test_an_unsure_operator_holds_and_keeps_control():
    """The operator's hand below the confidence floor: held (not handed over), back in control once sure again."""
    stage = UserStage("right", min_joint_confidence=0.25)
    first = _sure(_frame({3: 2.0, 7: 2.5}), 3, 0.9)
    stage.run(first)
    assert first.body_id == 3
    unsure = _sure(_frame({3: 2.0, 7: 2.5}), 3, 0.0)
    stage.run(unsure)
    assert unsure.body_id is None and unsure.operator_held == 3 and stage.engaged == 3
    back = _sure(_frame({3: 2.0, 7: 2.5}), 3, 0.9)
    stage.run(back)
    assert back.body_id == 3
    assert stage.status() == {"operator_held": {"low_confidence": 1}}


def test_confidence_of_joints_the_mapping_does_not_read_is_ignored():
    """A left hand out of view does not stop a right-handed operator; with the floor at 0 nothing does."""
    frame = _frame({3: 2.0})
    frame.confidence[3] = {"hand_left": 0.0, "foot_right": 0.0}
    stage = UserStage("right", min_joint_confidence=0.25)
    stage.run(frame)
    assert frame.body_id == 3
    off = UserStage("left", min_joint_confidence=0.0)
    off.run(frame)
    assert frame.body_id == 3


def test_an_unsure_bystander_is_never_chosen():
    """Nobody engaged yet: the closest body is unsure, so the next closest takes control."""
    stage = UserStage("right", min_joint_confidence=0.25)
    frame = _sure(_frame({3: 2.0, 7: 2.5}), 3, 0.1)
    stage.run(frame)
    assert frame.body_id == 7 and frame.operator_held is None

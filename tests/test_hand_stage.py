"""Hand stage: calibrated probability in HandState, and abstention ("uncertain") that holds the gripper."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from teleopd import messages
from teleopd.config import BindingConfig, HandConfig
from teleopd.pipeline import Frame
from teleopd.sim import Subject, render_frame
from teleopd.sim.raycast import RIGHT_HAND, person_label
from teleopd.sim.sampling import sample_hand_scene
from teleopd.sim.sensor import Sensor
from teleopd.stages.hand import HandStage


def _frames(closed: bool, n: int, seed: int) -> list[Frame]:
    """Rendered frames of one subject's hand (open or closed), as the daemon's pipeline sees them."""
    sensor, rng = Sensor(), np.random.default_rng(seed)
    out = []
    subject = Subject.sample(rng, 0)
    while len(out) < n:
        scene, _ = sample_hand_scene(rng, subject, closed, depth_range=(1.2, 2.2))
        joints = scene.people_in_camera(solids=False)[0][0]
        u, v = sensor.project(joints["hand_right"])
        if not (40 <= u < sensor.width - 40 and 40 <= v < sensor.height - 40):
            continue  # the hand is out of view
        frame = render_frame(scene, sensor, rng)
        if (frame.labels == person_label(0, RIGHT_HAND)).sum() < 300:
            continue  # hidden: nothing to classify
        out.append(Frame("kinect0", len(out), 0, 0, 0.0, {1: {k: np.asarray(v) for k, v in joints.items()}},
                         depth=frame.depth, intrinsics=sensor.intrinsics, body_id=1))
    return out


@pytest.fixture(scope="module")
def rendered():
    return _frames(True, 6, 1), _frames(False, 6, 2)


@pytest.fixture
def stage_frames(rendered):
    """Fresh copies (no outputs yet) of the rendered closed and open frames."""
    return tuple([dataclasses.replace(f, outputs=[], results={}) for f in fs] for fs in rendered)


def _hand(frame: Frame) -> dict:
    (msg,) = [m for name, m in frame.outputs if name == "hand"]
    return msg


def test_hand_state_carries_the_calibrated_probability(stage_frames):
    """p_closed_calibrated is the classifier's temperature-scaled p_closed, in [0, 1]."""
    stage = HandStage(BindingConfig(hand=HandConfig(uncertain_below=0.0)))
    closed, _ = stage_frames
    for f in closed:
        stage.run(f)
        msg = _hand(f)
        assert 0.0 <= msg["p_closed_calibrated"] <= 1.0
        assert msg["p_closed_calibrated"] == pytest.approx(stage.classifier.calibrated(msg["p_closed"]), abs=1e-6)
        messages.decode(messages.encode(msg), expect="teleop.HandState")  # valid against the schema


def test_out_of_distribution_crop_is_uncertain_and_the_state_holds(stage_frames):
    """A crop outside the training range gets reason "uncertain", raw unknown, and the filter keeps closed."""
    stage = HandStage(BindingConfig(hand=HandConfig(uncertain_below=0.0)))
    closed, opened = stage_frames
    for f in closed:
        stage.run(f)
    assert stage.filter.state == 1, [(_hand(f)["raw"], _hand(f)["p_closed"]) for f in closed]
    stage.classifier = copy.copy(stage.classifier)
    stage.classifier.fg_range = (0.999, 1.0)  # nothing real is this full: every crop is out of range
    for f in opened:
        stage.run(f)
        msg = _hand(f)
        assert (msg["raw"], msg["reason"], msg["filtered"]) == ("unknown", "uncertain", "closed")


def test_low_confidence_abstains_only_below_the_threshold(stage_frames):
    """With uncertain_below above every frame's confidence, all frames abstain; with 0.5, none do."""
    closed, _ = stage_frames
    never = HandStage(BindingConfig(hand=HandConfig(uncertain_below=0.5)))
    always = HandStage(BindingConfig(hand=HandConfig(uncertain_below=0.999999)))
    for f in closed:
        g = dataclasses.replace(f, outputs=[], results={})
        never.run(f)
        always.run(g)
        assert _hand(f)["raw"] in ("open", "closed") and "reason" not in _hand(f)
        conf = max(_hand(g)["p_closed_calibrated"], 1 - _hand(g)["p_closed_calibrated"])
        if conf < 0.999999:
            assert _hand(g)["reason"] == "uncertain"

"""Temperature scaling and calibration error of gesture probabilities, and their wire field."""

import numpy as np
import pytest

from teleopd import messages
from teleopd.gesture.calibration import expected_calibration_error, fit_temperature, scaled


def test_fit_recovers_the_temperature_of_overconfident_scores():
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 2, (4000, 6))
    labels = np.array([rng.choice(6, p=np.exp(z) / np.exp(z).sum()) for z in logits])  # calibrated at T = 1
    overconfident = scaled(np.exp(logits) / np.exp(logits).sum(1, keepdims=True), 1 / 3)  # logits × 3
    assert fit_temperature(overconfident, labels) == pytest.approx(3.0, rel=0.1)


def test_scaling_keeps_the_ranking_and_sums_to_one():
    p = np.array([[0.9, 0.05, 0.05], [0.2, 0.5, 0.3]])
    q = scaled(p, 2.5)
    np.testing.assert_allclose(q.sum(1), 1.0)
    assert (q.argmax(1) == p.argmax(1)).all() and q[0, 0] < p[0, 0]
    np.testing.assert_allclose(scaled(p, 1.0), p)


def test_ece_of_known_bins():
    conf = np.array([0.95] * 10 + [0.55] * 10)
    correct = np.array([True] * 9 + [False] + [True] * 5 + [False] * 5)
    # bin 0.9–1: accuracy 0.9 vs 0.95; bin 0.5–0.6: 0.5 vs 0.55; each half the events
    assert expected_calibration_error(conf, correct) == pytest.approx(0.05)


def test_gesture_event_probabilities_round_trip_and_are_checked():
    scores = {g: 1 / len(messages.GESTURES) for g in messages.GESTURES}
    event = messages.make("teleop.GestureEvent", sensor_id="kinect0", seq=1, stamp_ns=2, body_id=1, label="stop",
                          confidence=0.5, scores=scores, probabilities=scores)
    assert messages.decode(messages.encode(event))["probabilities"] == scores
    bad = dict(event, probabilities={**scores, "stop": 1.5})
    with pytest.raises(messages.MessageError) as e:
        messages.decode(messages.encode(bad))
    assert "probabilities" in str(e.value)

"""Shipped gesture model and online recognizer on a fresh simulated stream of a held-out subject."""

from dataclasses import replace

import numpy as np
import pytest

from teleopd.config import GestureConfig
from teleopd.gesture import model as gm
from teleopd.gesture.recognizer import GestureRecognizer
from teleopd.gesture.motion import MotionImager
from teleopd.gesture.training import coverage
from teleopd.sim import Sensor
from teleopd.sim.streams import FPS, plan_stream, render_stream

HELD_OUT = 9  # a subject the shipped model was not trained on (see MODEL_CARD.md)
SEED = 4242  # not a training seed: fresh performances
STEP = 2  # the recognizer samples 15 Hz of the 30 fps stream: only those frames are rendered


@pytest.fixture(scope="module")
def stream():
    """Five commands (one each) with idle gaps, then 8 s idle; rendered at the recognizer's 15 Hz."""
    plan = plan_stream(SEED, HELD_OUT, 5, idle_s=(2.5, 3.0))
    plan = replace(plan, duration_s=plan.duration_s + 8.0)
    sensor = Sensor()
    frames = list(render_stream(plan, SEED, sensor, step=STEP))
    return plan, frames, sensor


def test_shipped_model_above_floor_on_fresh_windows(stream):
    plan, frames, sensor = stream
    model = gm.load()
    cfg = GestureConfig()
    t = cfg.window_frames
    imager = MotionImager(t)
    segs = [(round(s * FPS / STEP), round(e * FPS / STEP), gm.CLASSES.index(lab))
            for lab, s, e in plan.segments()]
    images, labels = [], []
    for k, f in enumerate(frames):
        imager.push(f.depth, sensor.intrinsics, f.joints)
        if imager.filled < t:
            continue
        for s, e, lab in segs:
            if 0 <= k - e <= 4 and coverage(s, e, k, t) >= 0.7:  # windows just after a gesture ends
                images.append(imager.image())
                labels.append(lab)
        if all(coverage(s, e, k, t) == 0 for s, e, _ in segs) and k % 5 == 0:
            images.append(imager.image())
            labels.append(gm.CLASSES.index("stand"))
    pred = gm.predict_proba(model, np.stack(images)).argmax(1)
    accuracy = float(np.mean(pred == np.asarray(labels)))
    assert len(set(labels)) == 6
    assert accuracy >= 0.8, accuracy


def test_recognizer_one_event_per_gesture_none_when_idle(stream):
    plan, frames, sensor = stream
    cfg = GestureConfig()
    rec = GestureRecognizer(gm.load(), cfg)
    events = [r for f in frames if (r := rec.push(f.depth, sensor.intrinsics, f.joints, f.stamp_s)) is not None]
    segs = plan.segments()
    window_s = cfg.window_frames / cfg.sample_hz
    last_end = segs[-1][2]
    assert not [e for e in events if e.stamp_s > last_end + window_s + 0.5], "event during the idle tail"
    per_segment = [[e for e in events if s <= e.stamp_s <= end + window_s + 0.5] for _, s, end in segs]
    assert sum(map(len, per_segment)) == len(events), "event while idle between gestures"
    assert all(len(p) <= 1 for p in per_segment), "more than one event for one gesture"
    correct = sum(len(p) == 1 and p[0].label == lab for p, (lab, _, _) in zip(per_segment, segs))
    assert correct >= 4, [(lab, [e.label for e in p]) for p, (lab, _, _) in zip(per_segment, segs)]


def test_a_recorded_trace_replays_to_the_same_events_across_a_reset(stream):
    plan, frames, sensor = stream
    cfg = replace(GestureConfig(), refractory_s=30.0)  # only a reset lets the same label through again
    rec = GestureRecognizer(gm.load(), cfg)
    rec.trace = []
    live = []
    for f in frames:
        if (r := rec.push(f.depth, sensor.intrinsics, f.joints, f.stamp_s)) is not None:
            live.append((r.label, r.stamp_s))
            rec.reset()  # as the daemon does when the user changes
    assert len(live) >= 2 and rec.trace.count(None) == len(live)
    replayed = GestureRecognizer(gm.load(), cfg).replay(rec.trace)
    assert [(e.label, e.stamp_s) for e in replayed] == live


def test_recognizer_ignores_frames_without_body():
    rec = GestureRecognizer(gm.load(), GestureConfig())
    depth = np.zeros((480, 640), np.uint16)
    assert all(rec.push(depth, (580.0, 580.0, 319.5, 239.5), None, i / 30) is None for i in range(90))


def _scripted(rec: GestureRecognizer, script):
    """Events of decide() over (label, probability, motion level) per window, 15 windows/s."""
    events = []
    for i, (label, p, level) in enumerate(script):
        probs = np.full(len(gm.CLASSES), (1 - p) / (len(gm.CLASSES) - 1), np.float32)
        probs[gm.CLASSES.index(label)] = p
        if (e := rec.decide(probs, i / 15, np.full(3, level))) is not None:
            events.append((e.label, i))
    return events


MOVING, STILL = 0.004, 0.0002


def test_event_waits_until_the_motion_settles():
    rec = GestureRecognizer(gm.load(), GestureConfig(consecutive=3, settle_frames=2, settle_motion=0.001))
    script = [("circle", 0.99, MOVING)] * 10 + [("circle", 0.99, STILL)] * 5 + [("stand", 0.99, STILL)] * 5
    assert _scripted(rec, script) == [("circle", 10)]  # the first still window, then one event only


def test_a_label_overturned_while_moving_never_fires():
    # A half-done circle reads as point_left, confidently, while the hand still moves (the failure
    # the settling is for); the window then changes its mind and the circle fires when the hand stops.
    rec = GestureRecognizer(gm.load(), GestureConfig(consecutive=3, settle_frames=2, settle_motion=0.001))
    script = ([("point_left", 0.99, MOVING)] * 6 + [("circle", 0.6, MOVING)] * 3 + [("circle", 0.99, MOVING)] * 6
              + [("circle", 0.99, STILL)] * 3)
    assert _scripted(rec, script) == [("circle", 15)]


def test_settle_zero_emits_at_once():
    rec = GestureRecognizer(gm.load(), GestureConfig(consecutive=3, settle_frames=0))
    assert _scripted(rec, [("stop", 0.99, MOVING)] * 6) == [("stop", 2)]


def test_a_different_gesture_may_follow_at_once():
    # Back-to-back commands (stop, then circle 0.3 s later): the refractory period holds back only a
    # repeat of the same label, so the circle is not swallowed.
    rec = GestureRecognizer(gm.load(), GestureConfig(consecutive=2, settle_frames=0, refractory_s=2.0))
    script = [("stop", 0.99, STILL)] * 4 + [("circle", 0.99, STILL)] * 4
    assert _scripted(rec, script) == [("stop", 1), ("circle", 5)]


def test_the_same_gesture_is_held_back_for_the_refractory_period():
    # stop, a glimpse of stand (which re-arms the label), stop again within 2 s: one event; after 2 s: two.
    cfg = GestureConfig(consecutive=2, settle_frames=0, refractory_s=2.0)
    again = [("stop", 0.99, STILL)] * 3 + [("stand", 0.99, STILL)] + [("stop", 0.99, STILL)] * 3
    assert _scripted(GestureRecognizer(gm.load(), cfg), again) == [("stop", 1)]
    later = [("stop", 0.99, STILL)] * 3 + [("stand", 0.99, STILL)] * 30 + [("stop", 0.99, STILL)] * 3
    assert _scripted(GestureRecognizer(gm.load(), cfg), later) == [("stop", 1), ("stop", 34)]


def test_event_carries_calibrated_probabilities():
    model = gm.load()
    model.temperature = 2.0
    rec = GestureRecognizer(model, GestureConfig(consecutive=1, settle_frames=0))
    probs = np.full(len(gm.CLASSES), 0.002, np.float32)
    probs[gm.CLASSES.index("stop")] = 0.99
    event = rec.decide(probs, 0.0, np.zeros(1))
    assert event is not None and event.confidence == pytest.approx(0.99)
    assert sum(event.probabilities.values()) == pytest.approx(1.0)
    # T = 2: p ∝ sqrt(raw); the top class stays on top, less sure than the raw softmax
    expected = np.sqrt(0.99) / (np.sqrt(0.99) + 5 * np.sqrt(0.002))
    assert event.probabilities["stop"] == pytest.approx(expected, rel=1e-5)


STANDING = {"hip_center": (0.0, 0.0, 2.0), "spine": (0.0, -0.2, 2.0), "shoulder_center": (0.0, -0.45, 2.0),
            "head": (0.0, -0.6, 2.0)}
DEPTH = np.zeros((480, 640), np.uint16)


def _push_stamps(rec: GestureRecognizer, stamps) -> None:
    for t in stamps:
        rec.push(DEPTH, (580.0, 580.0, 319.5, 239.5), STANDING, t)


def test_samples_are_taken_by_time_not_by_arrival():
    # 3 s at 30 fps with every 3rd frame lost: the window still holds one sample per 1/15 s.
    rec = GestureRecognizer(gm.load(), GestureConfig(sample_hz=15.0, window_frames=100))
    _push_stamps(rec, [i / 30 for i in range(90) if i % 3 != 2])
    assert rec.imager.filled == 45 - 1  # 45 samples, 44 differences (counting arrivals would give 29)


def test_stamp_jitter_and_sensor_rate_do_not_change_the_sample_rate():
    rng = np.random.default_rng(0)
    for fps in (30.0, 60.0, 15.0):
        rec = GestureRecognizer(gm.load(), GestureConfig(sample_hz=15.0, window_frames=100))
        n = int(4 * fps)  # 4 s
        _push_stamps(rec, [i / fps + rng.uniform(-0.004, 0.004) for i in range(n)])
        assert rec.imager.filled == 60 - 1, fps  # 60 samples of 4 s at 15 Hz, whatever the sensor's rate


def test_windows_are_judged_at_most_at_the_sample_rate():
    rec = GestureRecognizer(gm.load(), GestureConfig(sample_hz=15.0))
    rec.trace = []
    _push_stamps(rec, [i / 60 for i in range(int(6 * 60))])  # 6 s at 60 fps
    stamps = np.array([w[0] for w in rec.trace if w is not None])
    assert len(stamps) > 0 and np.all(np.diff(stamps) > 1 / 15 - 0.02)


def test_a_lost_sample_is_spread_over_its_slot():
    # Both frames of one 1/15 s slot lost: the next frame stands for two samples, the window keeps its span.
    rec = GestureRecognizer(gm.load(), GestureConfig(sample_hz=15.0, window_frames=100))
    _push_stamps(rec, [i / 30 for i in range(40) if i not in (20, 21)])
    assert rec.imager.filled == 20 - 1


def test_a_long_gap_or_stamps_going_back_restart_the_window():
    rec = GestureRecognizer(gm.load(), GestureConfig(sample_hz=15.0))
    _push_stamps(rec, [i / 30 for i in range(41)])
    assert rec.imager.filled == 20
    _push_stamps(rec, [60 / 30])  # 0.6 s late: a difference across it would show all of that motion at once
    assert rec.imager.filled == 0
    _push_stamps(rec, [i / 30 for i in range(62, 80)])
    assert rec.imager.filled == 9
    _push_stamps(rec, [3 / 30])  # stamps went back (a restarted sensor)
    assert rec.imager.filled == 0

"""Scenario scripts: lengths, marked transitions, gesture coverage, invariance and determinism."""

from itertools import islice

import numpy as np

from teleopd.sim import Sensor
from teleopd.sim.gestures import GESTURES
from teleopd.sim.scenarios import SCENARIOS, play

SMALL = Sensor().scaled(0.25)  # 160×120: the truth does not depend on resolution


def _truths(name, seed=0, n=None):
    it = play(name, seed, SMALL)
    return [t for _, t, _ in (islice(it, n) if n else it)]


def test_pick_and_place_open_close_carry_open_with_marked_transitions():
    tr = _truths("pick_and_place")
    assert 180 <= len(tr) <= 230  # paper 1 §4.3: sequences of about 200 frames
    labels = [t["hand"] for t in tr if not t["transition"]]
    runs = [labels[0]] + [b for a, b in zip(labels, labels[1:]) if a != b]
    assert runs == ["open", "closed", "open"]
    trans = [i for i, t in enumerate(tr) if t["transition"]]
    assert 4 <= len(trans) <= 30  # two short marked transitions
    assert all(t["gesture"] == "stand" and t["scenario"] == "pick_and_place" for t in tr)


def test_gestures_scenario_performs_all_six_with_phase():
    tr = _truths("gestures", seed=2)
    seen = {t["gesture"] for t in tr}
    assert seen == set(GESTURES)
    for g in GESTURES[:-1]:
        ph = [t["gesture_phase"] for t in tr if t["gesture"] == g]
        assert ph[0] < 0.05 and ph[-1] > 0.9 and all(np.diff(ph) >= 0)
    assert all(t["gesture_phase"] == 0 for t in tr if t["gesture"] == "stand")
    assert all(t["gesture"] == "stand" for t in tr[-30:])  # the user rests after the last gesture


def _invariant_hand(j):
    """Paper 1 §3.2: the right hand in the torso basis, normalized by arm length."""
    J = {k: np.array(v) for k, v in j.items()}
    v = J["shoulder_center"] - J["spine"]
    v /= np.linalg.norm(v)
    h = J["shoulder_left"] - J["shoulder_right"]
    h /= np.linalg.norm(h)
    n = np.cross(h, v)
    n /= np.linalg.norm(n)
    arm = np.linalg.norm(J["elbow_right"] - J["shoulder_right"]) + np.linalg.norm(J["hand_right"] - J["elbow_right"])
    u = (J["hand_right"] - J["shoulder_right"]) / arm
    return np.array([u @ n, u @ h, u @ v])


def test_walk_turn_moves_and_turns_the_body_but_not_the_hand_relative_to_it():
    tr = _truths("walk_turn")
    hips = np.array([t["joints"]["hip_center"] for t in tr])
    assert np.ptp(hips[:, 0]) > 1.0  # walks across
    inv = np.array([_invariant_hand(t["joints"]) for t in tr])
    assert np.abs(inv - inv.mean(0)).max() < 0.06  # lean/gait only
    assert [t["hand"] for t in tr][0] == "open" and [t["hand"] for t in tr][-1] == "closed"


def test_two_people_and_dropouts_truth():
    tr = _truths("two_people", n=90)
    assert all(t["users"] == 2 for t in tr)
    frames = list(islice(play("dropouts", 0, SMALL), 300))
    flags = [(s.depth_dropout, s.skeleton_dropout, s.skip) for _, _, s in frames]
    assert any(f[0] for f in flags) and any(f[1] for f in flags) and any(f[2] for f in flags)
    for f, t, s in frames:
        assert t["dropout"] == (s.depth_dropout or s.skeleton_dropout or s.skip)
        if s.depth_dropout:
            assert not f.depth.any()
        if s.skeleton_dropout:
            assert f.bodies == [] and t["body_id"] == -1


def test_every_scenario_is_deterministic_by_seed():
    for name in SCENARIOS:
        a = list(islice(play(name, 5, SMALL), 40))
        b = list(islice(play(name, 5, SMALL), 40))
        assert [t for _, t, _ in a] == [t for _, t, _ in b]
        assert all(np.array_equal(x.depth, y.depth) for (x, _, _), (y, _, _) in zip(a, b))


def test_play_every_renders_every_nth_step_only():
    """play(every=3) yields the 0th, 3rd, 6th ... step of the full scenario, with their truth."""
    full = [t for _, t, _ in islice(play("gestures", 2, SMALL), 60)]
    some = [t for _, t, _ in islice(play("gestures", 2, SMALL, every=3), 20)]
    keys = ("scenario", "gesture", "gesture_phase", "hand", "users")
    assert [[t[k] for k in keys] for t in some] == [[t[k] for k in keys] for t in full[::3]]

"""Temporal hand filters on scripted probability streams."""

import numpy as np
import pytest

from teleopd.hand.filters import CLOSED, OPEN, ConsecutiveFilter, LlrFilter, PerFrameFilter, make_filter, run


def stream(*parts):
    """Concatenate (p_closed, n_frames) runs."""
    return [p for p, n in parts for _ in range(n)]


def first_change(states, start=0):
    changed = np.flatnonzero(np.asarray(states)[start:] != states[start])
    return start + int(changed[0]) if changed.size else None


def test_consecutive_switches_after_exactly_q_frames():
    states = run(ConsecutiveFilter(q=15), stream((0.0, 20), (1.0, 30)))
    assert first_change(states) == 20 + 14  # the 15th closed frame switches
    assert states[-1] == CLOSED


def test_consecutive_one_outlier_restarts_the_count():
    # The failure of paper 1's sequence 5: one wrong frame 7 frames after a change delays it by 7.
    p = stream((0.0, 20), (1.0, 6), (0.0, 1), (1.0, 30))
    assert first_change(run(ConsecutiveFilter(q=15), p)) == 27 + 14


def test_consecutive_unknown_breaks_the_run():
    p = stream((1.0, 10), (None, 1), (1.0, 10))
    assert not run(ConsecutiveFilter(q=15), p).any()


def test_llr_switches_in_threshold_over_clip_frames():
    states = run(LlrFilter(threshold=4.0, clip=2.0), stream((0.01, 20), (0.99, 20)))
    assert first_change(states) == 21  # two confident frames
    states = run(LlrFilter(threshold=6.0, clip=2.0), stream((0.01, 20), (0.99, 20)))
    assert first_change(states) == 22


def test_llr_never_switches_on_isolated_confident_errors():
    rng = np.random.default_rng(0)
    p = np.full(3000, 0.02)
    p[rng.choice(3000, 100, replace=False)] = 0.9999  # ~3% of frames, isolated, maximally confident
    p[1:][p[:-1] > 0.5] = 0.02  # keep them isolated
    assert not run(LlrFilter(4.0, 2.0), p).any()
    assert run(PerFrameFilter(), p).sum() > 0


def test_llr_is_slower_when_the_cnn_is_unsure():
    fast = first_change(run(LlrFilter(4.0, 2.0), stream((0.05, 10), (0.99, 20))))
    slow = first_change(run(LlrFilter(4.0, 2.0), stream((0.05, 10), (0.7, 20))))
    assert fast < slow < 10 + 15  # but still faster than Q = 15


def test_llr_symmetric_and_unknown_holds():
    f = LlrFilter(4.0, 2.0, state=CLOSED)
    assert f.update(None) == CLOSED
    assert run(f, stream((0.01, 5)))[-1] == OPEN


def test_llr_beats_consecutive_on_a_noisy_pick_and_place():
    # open 60, closed 90, open 60, with 4% confident flips and an unsure stretch while carrying.
    rng = np.random.default_rng(1)
    truth = np.array(stream((OPEN, 60), (CLOSED, 90), (OPEN, 60)))
    p = np.where(truth == CLOSED, rng.uniform(0.8, 1.0, truth.size), rng.uniform(0.0, 0.2, truth.size))
    flips = rng.random(truth.size) < 0.04
    p[flips] = 1.0 - p[flips]
    p[90:100] = 0.6
    states = {k: run(make_filter(k, q=15, threshold=6.0, clip=3.0), p) for k in ("none", "consecutive", "llr")}
    acc = {k: (s == truth).mean() for k, s in states.items()}
    switches = {k: int(np.count_nonzero(np.diff(s))) for k, s in states.items()}
    assert acc["llr"] > acc["consecutive"] and acc["llr"] >= acc["none"]
    assert switches["llr"] == 2 < switches["none"]  # exactly the two true changes


def test_make_filter_rejects_unknown():
    with pytest.raises(ValueError):
        make_filter("kalman", q=15, threshold=6.0, clip=3.0)


def test_scoring_ignores_transitions_and_counts_delay_and_spurious():
    from teleopd_train.hand.scoring import score_sequence

    truth = np.array(stream((OPEN, 30), (CLOSED, 60), (OPEN, 30)))
    transition = np.zeros(truth.size, bool)
    transition[25:30] = transition[85:90] = True  # the hand is closing / opening
    truth[27:30] = CLOSED  # the label flips mid-transition (curl >= 0.5)
    out = np.roll(truth, 6)  # an output 6 frames behind the label
    out[:6] = OPEN
    out[50] = OPEN  # one blip
    s = score_sequence(truth, transition, out, fps=30.0)
    assert s.scored_frames == truth.size - 10
    assert s.delays_ms == (100.0, 200.0) and s.label_delays_ms == (200.0, 200.0)
    assert s.spurious_switches == 2 and s.missed_switches == 0
    assert s.accuracy == pytest.approx(1 - 10 / 110)  # 3 + 6 late scored frames + the blip
    # The paper's allowance forgives the late frames, not the blip.
    assert score_sequence(truth, transition, out, 30.0, allowance=15).accuracy == pytest.approx(1 - 1 / 110)

"""Online scoring: Levenshtein accuracy, idle false triggers, delay."""

from teleopd_train.gesture.scoring import (
    MISSED,
    Segment,
    edit_distance,
    event_outcomes,
    gesture_outcomes,
    levenshtein_accuracy,
    score_stream,
)


def test_edit_distance():
    """Edit distance is Levenshtein's; accuracy is 1 - distance / number of true gestures."""
    assert edit_distance("kitten", "sitting") == 3
    assert edit_distance([], ["stop"]) == 1
    assert levenshtein_accuracy(["stop", "circle"], ["stop", "circle"]) == 1.0
    assert levenshtein_accuracy(["stop", "circle"], ["stop", "stop", "circle"]) == 0.5


def test_score_stream_counts_idle_triggers_and_delays():
    """An event outside every gesture is a false trigger; delays run from each gesture's end."""
    segs = [Segment("stop", 2.0, 3.0), Segment("circle", 10.0, 12.0)]
    events = [("stop", 3.2), ("point_left", 6.0), ("circle", 12.5)]
    s = score_stream(segs, events, duration_s=20.0, tail_s=1.0)
    assert s.false_triggers == 1 and s.edit_distance == 1
    assert s.idle_s == 20.0 - 2.0 - 3.0
    assert [round(d, 3) for d in s.delays_s] == [0.2, 0.5]
    assert (s + s).false_per_min == s.false_per_min


def test_event_outcomes_mark_the_first_right_event_of_each_gesture():
    segs = [Segment("stop", 2.0, 3.0), Segment("circle", 10.0, 12.0)]
    events = [("stop", 3.2), ("stop", 3.5), ("point_left", 6.0), ("turn_around", 11.0), ("circle", 12.5)]
    assert event_outcomes(segs, events, tail_s=1.0) == [True, False, False, False, True]


def test_gesture_outcomes_name_the_first_event_of_each_gesture_or_a_miss():
    """Each true gesture's outcome is its first event's label in its window; no event there is a miss."""
    segs = [Segment("stop", 2.0, 3.0), Segment("circle", 10.0, 12.0), Segment("stop", 20.0, 21.0)]
    events = [("stop", 3.2), ("stop", 3.5), ("point_left", 6.0), ("turn_around", 11.0), ("circle", 12.5)]
    assert gesture_outcomes(segs, events, tail_s=1.0) == ["stop", "turn_around", MISSED]

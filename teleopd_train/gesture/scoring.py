"""Scoring of online recognition on continuous streams: Levenshtein accuracy, false triggers, delay."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


def edit_distance(a: Sequence[str], b: Sequence[str]) -> int:
    """Levenshtein distance between two label sequences (insert, delete, substitute cost 1)."""
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i]
        for j, y in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (x != y)))
        prev = cur
    return prev[-1]


def levenshtein_accuracy(truth: Sequence[str], events: Sequence[str]) -> float:
    """1 − edit distance / number of true gestures."""
    return 1.0 - edit_distance(truth, events) / max(1, len(truth))


@dataclass(frozen=True)
class Segment:
    """One performed gesture in a stream: label and [start, end] in seconds."""

    label: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class StreamScore:
    """Online metrics of one or more streams."""

    true_gestures: int
    events: int
    edit_distance: int
    idle_s: float
    false_triggers: int
    delays_s: tuple[float, ...]

    @property
    def accuracy(self) -> float:
        """Levenshtein accuracy."""
        return 1.0 - self.edit_distance / max(1, self.true_gestures)

    @property
    def false_per_min(self) -> float:
        """Events during idle, per minute of idle."""
        return self.false_triggers / max(self.idle_s / 60.0, 1e-9)

    def __add__(self, other: StreamScore) -> StreamScore:
        return StreamScore(
            self.true_gestures + other.true_gestures, self.events + other.events,
            self.edit_distance + other.edit_distance, self.idle_s + other.idle_s,
            self.false_triggers + other.false_triggers, self.delays_s + other.delays_s,
        )


def score_stream(
    segments: Sequence[Segment],
    events: Sequence[tuple[str, float]],
    duration_s: float,
    tail_s: float,
) -> StreamScore:
    """Score (label, stamp) events against true segments; an event up to tail_s after a segment belongs to it.

    The motion window keeps a gesture visible for its memory size after the gesture ends, so the
    time from a segment's start to tail_s after its end is the gesture's; everything else is idle.
    """
    truth = [s.label for s in segments]
    predicted = [label for label, _ in events]
    owned = [(s.start_s, s.end_s + tail_s) for s in segments]
    false = 0
    delays: list[float] = []
    matched: set[int] = set()
    for label, t in events:
        hit = next((i for i, (a, b) in enumerate(owned) if a <= t <= b), None)
        if hit is None:
            false += 1
        elif segments[hit].label == label and hit not in matched:
            matched.add(hit)
            delays.append(t - segments[hit].end_s)
    busy = sum(min(b, duration_s) - a for a, b in owned)
    return StreamScore(len(truth), len(events), edit_distance(truth, predicted),
                       max(0.0, duration_s - busy), false, tuple(delays))


def event_outcomes(segments: Sequence[Segment], events: Sequence[tuple[str, float]], tail_s: float) -> list[bool]:
    """Per event: True when it is the first event of a true gesture (start to tail_s after its end) with its label."""
    matched: set[int] = set()
    out = []
    for label, t in events:
        hit = next((i for i, s in enumerate(segments) if s.start_s <= t <= s.end_s + tail_s), None)
        ok = hit is not None and hit not in matched and segments[hit].label == label
        if ok:
            matched.add(hit)
        out.append(ok)
    return out


MISSED = "none"  # the outcome of a gesture no event was given for


def gesture_outcomes(segments: Sequence[Segment], events: Sequence[tuple[str, float]], tail_s: float) -> list[str]:
    """Per true gesture: the label of the first event from its start to tail_s after its end, or MISSED."""
    out = []
    for s in segments:
        first = next((label for label, t in events if s.start_s <= t <= s.end_s + tail_s), None)
        out.append(MISSED if first is None else first)
    return out

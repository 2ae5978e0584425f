"""Scoring filtered hand states against ground truth, as paper 1 §4.3 does, plus delay and spurious switches."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SequenceScore:
    """Accuracy and switching behaviour of one state stream on one sequence."""

    accuracy: float  # correct / scored frames (transition and unknown-truth frames are not scored)
    scored_frames: int
    delays_ms: tuple[float, ...]  # per true state change: first output of the new state − its first clear frame
    label_delays_ms: tuple[float, ...]  # the same, from the frame the truth label flips (mid-transition)
    missed_switches: int  # true changes the output never followed before the next change
    spurious_switches: int  # output changes that follow no true change
    minutes: float

    @property
    def mean_delay_ms(self) -> float:
        """Mean switch delay (nan without switches)."""
        return float(np.mean(self.delays_ms)) if self.delays_ms else float("nan")

    @property
    def spurious_per_min(self) -> float:
        """Spurious output changes per minute."""
        return self.spurious_switches / self.minutes if self.minutes else float("nan")


def segments(truth: np.ndarray, scored: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end exclusive, label) runs of one label among scored frames, joined across unscored gaps."""
    idx = np.flatnonzero(scored)
    out: list[tuple[int, int, int]] = []
    for i in idx:
        if out and out[-1][2] == truth[i]:
            out[-1] = (out[-1][0], int(i) + 1, out[-1][2])
        else:
            out.append((int(i), int(i) + 1, int(truth[i])))
    return out


def score_sequence(truth: np.ndarray, transition: np.ndarray, states: np.ndarray, fps: float = 30.0,
                   allowance: int = 0) -> SequenceScore:
    """Score `states` (0/1 per frame) against `truth` (0 open, 1 closed, -1 unknown).

    Transition frames and frames of unknown truth are ignored (paper 1: "even a ground truth label
    is ambiguous"). `allowance` frames after each state change also accept the previous state: the
    paper's "delay of 15 frames" granted to its Q = 15 filter.
    """
    truth = np.asarray(truth)
    states = np.asarray(states)
    scored = ~np.asarray(transition, bool) & (truth >= 0)
    segs = segments(truth, scored)
    ok = (states == truth) & scored
    if allowance:
        for (_, _, prev), (s1, _, _) in zip(segs, segs[1:]):
            window = np.zeros_like(scored)
            window[s1: s1 + allowance] = True
            ok |= window & scored & (states == prev)
    delays, label_delays, missed, matched = [], [], 0, 0
    for k in range(1, len(segs)):
        start_prev_end = segs[k - 1][1]  # the output may follow from the end of the previous clear run
        new, first_clear = segs[k][2], segs[k][0]
        horizon = segs[k + 1][0] if k + 1 < len(segs) else len(states)
        hit = np.flatnonzero(states[start_prev_end:horizon] == new)
        flip = start_prev_end + int(np.flatnonzero(truth[start_prev_end:] == new)[0])
        if hit.size:
            delays.append((start_prev_end + int(hit[0]) - first_clear) * 1000.0 / fps)
            label_delays.append((start_prev_end + int(hit[0]) - flip) * 1000.0 / fps)
            matched += 1
        else:
            missed += 1
    # Switches of the output after the first scored frame; those that followed a true change are not spurious.
    first = segs[0][0] if segs else 0
    switches = int(np.count_nonzero(np.diff(states[first:]) != 0))
    initial_wrong = int(bool(segs) and states[first] != segs[0][2])
    spurious = max(0, switches - matched - initial_wrong)
    n = int(scored.sum())
    return SequenceScore(float(ok.sum() / n) if n else float("nan"), n, tuple(delays), tuple(label_delays), missed,
                         spurious, len(states) / fps / 60.0)

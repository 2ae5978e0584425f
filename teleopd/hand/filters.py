"""Temporal filters turning per-frame p_closed into a stable open/closed command (paper 1 §3.4 and better)."""

from __future__ import annotations

import math
from typing import Iterable, Protocol

import numpy as np

OPEN, CLOSED = 0, 1


class HandFilter(Protocol):
    """A causal filter over per-frame probabilities; `None` means the frame's state is unknown."""

    state: int

    def update(self, p_closed: float | None) -> int:
        """Fold in one frame, return the filtered state (OPEN or CLOSED)."""
        ...

    def reset(self, state: int = OPEN) -> None:
        """Forget the history (e.g. a new user)."""
        ...


class ConsecutiveFilter:
    """Paper 1 §3.4: switch only after Q consecutive per-frame labels disagree with the current state."""

    def __init__(self, q: int, state: int = OPEN) -> None:
        if q < 1:
            raise ValueError(f"ConsecutiveFilter: q must be >= 1, got {q}")
        self.q = q
        self.reset(state)

    def reset(self, state: int = OPEN) -> None:
        """Forget the run of disagreeing labels."""
        self.state = state
        self._run = 0

    def update(self, p_closed: float | None) -> int:
        """Per-frame label = argmax (p_closed >= 0.5); an unknown frame breaks the run."""
        if p_closed is None:
            self._run = 0
            return self.state
        label = CLOSED if p_closed >= 0.5 else OPEN
        self._run = self._run + 1 if label != self.state else 0
        if self._run >= self.q:
            self.state, self._run = label, 0
        return self.state


class LlrFilter:
    """Sequential test on the CNN's log-likelihood ratio: a CUSUM for the opposite state.

    Each frame contributes e = clip(log(p/(1-p)), ±clip) evidence for "closed". While the command
    is open the filter accumulates S = max(0, S + e) and switches to closed when S >= threshold
    (mirrored while closed). This is the log-odds form of a two-state HMM forward filter whose
    posterior saturates: the floor at 0 is what a small per-frame switch probability does to the
    prior, so old evidence for the current state cannot delay a genuine change.

    - `clip` bounds what one frame can say, so one confident mistake (p = 0.999) never switches;
      it also sets the fastest switch: ceil(threshold / clip) frames of confident agreement.
    - `threshold` trades delay for robustness: about (threshold / clip) confident frames, more
      when the CNN is unsure (p near 0.5 adds little), and isolated errors are absorbed by the
      floor at 0 as soon as correct frames follow.
    The daemon's defaults (threshold 9, clip 6; HandConfig) were chosen on tuning sequences (pick-and-place
    seeds 100-109, never the evaluation seeds) by a fixed rule, see tools/eval_hand_filters.py: two
    confident frames (p >= 0.989 each) switch, weaker evidence takes more frames,
    against Q = 15 frames (500 ms) for the consecutive filter; one wrong frame, however confident,
    can never switch (6 < 9).
    """

    def __init__(self, threshold: float, clip: float, state: int = OPEN) -> None:
        if threshold <= 0 or clip <= 0:
            raise ValueError(f"LlrFilter: threshold and clip must be > 0, got {threshold}, {clip}")
        self.threshold = threshold
        self.clip = clip
        self.reset(state)

    def reset(self, state: int = OPEN) -> None:
        """Forget the accumulated evidence."""
        self.state = state
        self.evidence = 0.0  # S, evidence for the state we are not in

    def update(self, p_closed: float | None) -> int:
        """Fold in one frame's p_closed; an unknown frame adds no evidence."""
        if p_closed is None:
            return self.state
        e = log_odds(p_closed, self.clip)
        if self.state == CLOSED:
            e = -e
        self.evidence = max(0.0, self.evidence + e)
        if self.evidence >= self.threshold:
            self.state = OPEN if self.state == CLOSED else CLOSED
            self.evidence = 0.0
        return self.state


class PerFrameFilter:
    """No filtering: the per-frame argmax, the baseline of paper 1 Table 2."""

    def __init__(self, state: int = OPEN) -> None:
        self.reset(state)

    def reset(self, state: int = OPEN) -> None:
        """Set the held state."""
        self.state = state

    def update(self, p_closed: float | None) -> int:
        """argmax of this frame, or the held state if unknown."""
        if p_closed is not None:
            self.state = CLOSED if p_closed >= 0.5 else OPEN
        return self.state


def log_odds(p: float, clip: float) -> float:
    """log(p / (1 - p)) clipped to ±clip (p = 0 or 1 is fine)."""
    eps = 1e-12
    p = min(max(float(p), eps), 1.0 - eps)
    return max(-clip, min(clip, math.log(p / (1.0 - p))))


def make_filter(kind: str, *, q: int, threshold: float, clip: float) -> HandFilter:
    """Filter by name: "consecutive" (paper 1), "llr" (ours) or "none" (per-frame) (settings: HandConfig)."""
    if kind == "consecutive":
        return ConsecutiveFilter(q)
    if kind == "llr":
        return LlrFilter(threshold, clip)
    if kind == "none":
        return PerFrameFilter()
    raise ValueError(f"unknown hand filter {kind!r} (known: consecutive, llr, none)")


def run(filt: HandFilter, p_closed: Iterable[float | None]) -> np.ndarray:
    """Filtered state of every frame of a sequence (int8: 0 open, 1 closed)."""
    return np.array([filt.update(None if p is None or (isinstance(p, float) and math.isnan(p)) else p)
                     for p in p_closed], dtype=np.int8)

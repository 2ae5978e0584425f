"""Online gesture recognition: sliding motion window, confidence threshold, agreement, settling, refractory period."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from teleopd.config import GestureConfig
from teleopd.gesture import model as gm
from teleopd.gesture.motion import MotionImager

IDLE = "stand"  # the reference class: confident "stand" is no gesture
TRACE_LEVELS = 8  # motion levels kept per window: the most settle_frames can use in replays
# A frame this many representation steps late (sensor frames lost, or a stalled stream) restarts the
# window: a difference across the gap would show all of the missed motion at once.
MAX_LATE_STEPS = 3


@dataclass(frozen=True)
class GestureResult:
    """One recognized gesture: the label, its probability, every class's probability, the frame's stamp."""

    label: str
    confidence: float
    scores: dict[str, float] = field(default_factory=dict)
    stamp_s: float = 0.0


class GestureRecognizer:
    """Turns a live depth + skeleton stream into one GestureResult per performed gesture."""

    def __init__(self, model: gm.MCCNN | None = None, cfg: GestureConfig | None = None):
        self.model = model if model is not None else gm.load((cfg or GestureConfig()).model)
        self.model.eval()
        self.cfg = cfg or GestureConfig()
        if self.cfg.frame_step < 1:
            raise ValueError(f"gesture.frame_step must be >= 1, got {self.cfg.frame_step}")
        if not 0 <= self.cfg.settle_frames <= self.cfg.window_frames:
            raise ValueError(f"gesture.settle_frames must be in 0..window_frames, got {self.cfg.settle_frames}")
        if self.model.depth != 1:
            raise ValueError(f"recognizer feeds one motion image per channel; model has depth {self.model.depth}")
        self.imager = MotionImager(self.cfg.window_frames, self.model.size)
        # A window must hold most of a gesture before it is judged: a half-filled one looks like
        # the start of several gestures.
        self.min_fill = max(1, int(0.8 * self.cfg.window_frames))
        self.scores: dict[str, float] = {}  # the last window's class probabilities (for status/debug)
        # Set to a list to record (stamp, probs, motion levels newest first) per classified window;
        # None marks a reset, so a replay of the event logic resets where this run did.
        self.trace: list[tuple[float, np.ndarray, np.ndarray] | None] | None = None
        self._frames = 0  # frames used since the window (re)started
        self._pushed = 0  # frames pushed since the reset: the frame number when push() is given none
        self._next_seq: int | None = None  # sensor frame number of the next frame to use
        self._streak_label: str | None = None
        self._streak = 0
        self._last_event_s = -np.inf
        self._armed_for: str | None = None  # label of the last event until a window looks idle again
        self._pending: str | None = None  # a label that passed threshold and agreement, waiting to settle

    def reset(self) -> None:
        """Forget the stream (user lost or changed)."""
        self.imager.reset()
        self._frames = 0
        self._pushed = 0
        self._next_seq = None
        self._streak_label, self._streak = None, 0
        self._armed_for = None
        self._pending = None
        # The window restarts empty, so no event can come sooner than min_fill frames anyway.
        self._last_event_s = -np.inf
        self.scores = {}
        if self.trace and self.trace[-1] is not None:
            self.trace.append(None)

    def push(
        self,
        depth: np.ndarray,
        intrinsics: Any,
        joints: Mapping[str, Sequence[float]] | None,
        stamp_s: float,
        seq: int | None = None,
    ) -> GestureResult | None:
        """Add one frame (seq: the sensor's frame number); a GestureResult when a gesture was just recognized.

        Frames are chosen by sensor frame number, not by arrival: every frame_step-th frame the sensor
        took, so frames the sensor or the daemon dropped do not stretch the window's time span.
        """
        step = self.cfg.frame_step
        seq = self._pushed if seq is None else int(seq)
        self._pushed += 1
        if self._next_seq is not None:
            late = seq - self._next_seq
            if -step <= late < 0:
                return None  # the motion representation runs at fps / frame_step
            if late < -step or late >= MAX_LATE_STEPS * step:
                self.reset()  # the numbers went back (a restarted sensor, a replay) or frames were lost
        if self._next_seq is None:
            self._next_seq = seq + step
        else:  # on the sensor's frame grid: a late frame fills its slot, the next slot is the usual one
            self._next_seq += step * ((seq - self._next_seq) // step + 1)
        if not self.imager.push(depth, intrinsics, joints):
            self._streak_label, self._streak = None, 0
            return None
        self._frames += 1
        if self.imager.filled < self.min_fill or self._frames % self.cfg.stride_frames:
            return None
        probs = self.classify()
        levels = self.imager.motion_levels(
            self.cfg.settle_frames if self.trace is None else max(TRACE_LEVELS, self.cfg.settle_frames))
        if self.trace is not None:
            self.trace.append((stamp_s, probs, levels))
        return self._decide(probs, stamp_s, levels)

    def decide(self, probs: np.ndarray, stamp_s: float, levels: np.ndarray) -> GestureResult | None:
        """The event logic alone, on one window's class probabilities and motion levels (trace replays)."""
        self.scores = {c: float(p) for c, p in zip(self.model.classes, probs, strict=True)}
        return self._decide(probs, stamp_s, levels)

    def replay(self, trace: list) -> list[GestureResult]:
        """The events of a recorded trace through this event logic, resetting where the recording did."""
        events = []
        for window in trace:
            if window is None:
                self.reset()
            elif (e := self.decide(window[1], window[0], window[2])) is not None:
                events.append(e)
        return events

    def classify(self) -> np.ndarray:
        """Class probabilities of the current window."""
        x = torch.from_numpy(self.imager.image().astype(np.float32) / np.float32(255.0))[None, None]
        with torch.inference_mode():
            probs = torch.softmax(self.model(x), dim=1)[0].numpy()
        self.scores = {c: float(p) for c, p in zip(self.model.classes, probs, strict=True)}
        return probs

    def _decide(self, probs: np.ndarray, stamp_s: float, levels: np.ndarray) -> GestureResult | None:
        best = int(np.argmax(probs))
        label, conf = self.model.classes[best], float(probs[best])
        if label != self._pending:
            self._pending = None  # the window changed its mind before the motion settled
        if label == IDLE or conf < self.cfg.threshold:
            self._streak_label, self._streak = None, 0
            # Only a window that looks idle re-arms the same label: a brief dip in confidence
            # while the gesture is still in the window must not yield a second event for it.
            if label == IDLE:
                self._armed_for = None
        else:
            if label == self._streak_label:
                self._streak += 1
            else:
                self._streak_label, self._streak = label, 1
            # A different confident gesture is a new one (the refractory still applies).
            if label != self._armed_for and self._streak >= self.cfg.consecutive:
                self._pending = label
        if self._pending is None or not self._settled(levels):
            return None
        if stamp_s - self._last_event_s < self.cfg.refractory_s:
            return None
        # The same gesture stays in the window for up to t frames after it ends: one event, then
        # wait for the window to stop showing it.
        self._armed_for = label  # disarmed for this label until the window looks idle
        self._pending = None
        self._last_event_s = stamp_s
        return GestureResult(label, conf, dict(self.scores), stamp_s)

    def _settled(self, levels: np.ndarray) -> bool:
        """True when the newest settle_frames differences are all still (the user holds or has finished)."""
        n = self.cfg.settle_frames
        return n == 0 or (len(levels) >= n and float(np.max(levels[:n])) < self.cfg.settle_motion)

"""Online gesture recognition: a time-sampled motion window, threshold, agreement, settling, refractory period."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from teleopd.batching import Infer, drive
from teleopd.config import GestureConfig
from teleopd.gesture import network
from teleopd.gesture.calibration import scaled
from teleopd.gesture.motion import MotionImager

IDLE = "stand"  # the reference class: confident "stand" is no gesture
TRACE_LEVELS = 8  # motion levels kept per window: the most settle_frames can use in replays
# A gap of this many sample periods or more (sensor frames lost, a stalled stream) restarts the window:
# a difference across it would show seconds of motion at once. Shorter gaps are spread over their slots.
MAX_GAP_SAMPLES = 3
# A frame this early for its sample slot (fraction of the period) still fills it: sensor stamps jitter by
# a few ms, while the next frame of a 30 fps sensor is half a period away (of a 60 fps one, a quarter).
SLOT_TOLERANCE = 0.2


@dataclass(frozen=True)
class GestureResult:
    """One recognized gesture: the label, its probability, every class's probability, the frame's stamp."""

    label: str
    confidence: float
    scores: dict[str, float] = field(default_factory=dict)
    stamp_s: float = 0.0
    probabilities: dict[str, float] = field(default_factory=dict)  # calibrated (the model's temperature)


class GestureRecognizer:
    """Turns a live depth + skeleton stream into one GestureResult per performed gesture."""

    def __init__(self, model: network.GestureNet | None = None, cfg: GestureConfig | None = None):
        # model: the runtime GestureNet, or anything with its attributes and classify_batch (tools pass the
        # torch MCCNN of a candidate weights file)
        self.model = model if model is not None else network.load((cfg or GestureConfig()).model)
        self.cfg = cfg or GestureConfig()
        if not self.cfg.sample_hz > 0:
            raise ValueError(f"gesture.sample_hz must be > 0, got {self.cfg.sample_hz}")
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
        self.period_s = 1.0 / self.cfg.sample_hz
        self._frames = 0  # samples taken since the window (re)started
        self._origin_s: float | None = None  # stamp of the window's first sample: slot k is at origin + k·period
        self._slot = 0  # index of the next slot to fill
        self._last_s = -np.inf  # stamp of the newest frame seen
        self._streak_label: str | None = None
        self._streak = 0
        self._last_event_s = -np.inf
        self._last_label: str | None = None  # the refractory period holds back only a repeat of this label
        self._armed_for: str | None = None  # label of the last event until a window looks idle again
        self._pending: str | None = None  # a label that passed threshold and agreement, waiting to settle

    def reset(self) -> None:
        """Forget the stream (user lost or changed)."""
        self.imager.reset()
        self._frames = 0
        self._origin_s = None
        self._slot = 0
        self._last_s = -np.inf
        self._streak_label, self._streak = None, 0
        self._armed_for = None
        self._pending = None
        # The window restarts empty, so no event can come sooner than min_fill samples anyway.
        self._last_event_s = -np.inf
        self._last_label = None
        self.scores = {}
        if self.trace and self.trace[-1] is not None:
            self.trace.append(None)

    def push(
        self,
        depth: np.ndarray,
        intrinsics: Any,
        joints: Mapping[str, Sequence[float]] | None,
        stamp_s: float,
    ) -> GestureResult | None:
        """Add one frame (stamp_s: its capture time); a GestureResult when a gesture was just recognized.

        The window samples the stream at sample_hz by the frames' stamps, not by their count: the
        first frame at or just before each slot fills it, so a lost or late frame is replaced by its
        neighbour instead of stretching the window, and windows are judged at most sample_hz times a second.
        """
        return drive(self.steps(depth, intrinsics, joints, stamp_s))

    def steps(self, depth: np.ndarray, intrinsics: Any, joints: Mapping[str, Sequence[float]] | None,
              stamp_s: float):
        """push() as teleopd.batching steps: a due window is classified with every other recognizer's."""
        span = self._take(stamp_s)
        if span == 0:
            return None
        if not self.imager.push(depth, intrinsics, joints, span):
            self._streak_label, self._streak = None, 0
            return None
        self._frames += 1
        if self.imager.filled < self.min_fill or self._frames % self.cfg.stride_frames:
            return None
        probs = yield Infer(batch_classifier(self.model), self.imager.image())
        self.scores = {c: float(p) for c, p in zip(self.model.classes, probs, strict=True)}
        levels = self.imager.motion_levels(
            self.cfg.settle_frames if self.trace is None else max(TRACE_LEVELS, self.cfg.settle_frames))
        if self.trace is not None:
            self.trace.append((stamp_s, probs, levels))
        return self._decide(probs, stamp_s, levels)

    def _take(self, stamp_s: float) -> int:
        """Sample slots this frame fills (0: not a sample; >1: it closes a short gap), restarting on long gaps."""
        if self._origin_s is not None:
            slot = (stamp_s - self._origin_s) / self.period_s  # fractional slot index of this frame
            if stamp_s < self._last_s:
                self.reset()  # the stamps went back (a restarted sensor, a replay)
            elif slot < self._slot - SLOT_TOLERANCE:
                self._last_s = stamp_s
                return 0  # between two samples
            elif slot >= self._slot - SLOT_TOLERANCE + MAX_GAP_SAMPLES:
                self.reset()  # frames lost for too long
        self._last_s = stamp_s
        if self._origin_s is None:
            self._origin_s, self._slot = stamp_s, 1
            return 1
        filled = int(np.floor(slot + SLOT_TOLERANCE))  # the latest slot this frame stands for
        span = filled - self._slot + 1
        self._slot = filled + 1
        return span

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
        (probs,) = batch_classifier(self.model)([self.imager.image()])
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
            # A different confident gesture is a new one, at once: users chain commands (stop, then circle).
            if label != self._armed_for and self._streak >= self.cfg.consecutive:
                self._pending = label
        if self._pending is None or not self._settled(levels):
            return None
        if label == self._last_label and stamp_s - self._last_event_s < self.cfg.refractory_s:
            return None  # a repeat of the same command this soon is the same gesture seen again
        # The same gesture stays in the window for up to t samples after it ends: one event, then
        # wait for the window to stop showing it.
        self._armed_for = label  # disarmed for this label until the window looks idle
        self._pending = None
        self._last_event_s, self._last_label = stamp_s, label
        return GestureResult(label, conf, dict(self.scores), stamp_s, self.calibrated(probs))

    def calibrated(self, probs: np.ndarray) -> dict[str, float]:
        """Calibrated class probabilities of a window: softmax(logits / T), T the model's temperature."""
        p = scaled(probs, self.model.temperature)
        return {c: float(v) for c, v in zip(self.model.classes, p, strict=True)}

    def _settled(self, levels: np.ndarray) -> bool:
        """True when the newest settle_frames differences are all still (the user holds or has finished)."""
        n = self.cfg.settle_frames
        return n == 0 or (len(levels) >= n and float(np.max(levels[:n])) < self.cfg.settle_motion)


@lru_cache(maxsize=None)
def batch_classifier(model: network.GestureNet):
    """Class probabilities of several uint8 motion windows in one call of `model`: the same callable per model,
    so recognizers sharing it batch together (teleopd.batching)."""
    return model.classify_batch

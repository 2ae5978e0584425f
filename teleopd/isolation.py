"""Failure isolation of a binding: a stage that raises loses one frame, is counted, and can mark the binding degraded."""

from __future__ import annotations

import time
from collections import Counter, deque
from typing import Callable

from .config import GuardConfig

__all__ = ["StageError", "StageFailures"]


class StageError(Exception):
    """A stage raised while processing one frame; `kind` is "<stage>.<ExceptionType>"."""

    def __init__(self, stage: str, error: BaseException):
        super().__init__(f"stage {stage} raised {type(error).__name__}: {error}")
        self.stage = stage
        self.error = error
        self.kind = f"{stage}.{type(error).__name__}"


class StageFailures:
    """Failed frames of one binding: counts by kind, the degraded window, the run of consecutive failures."""

    def __init__(self, cfg: GuardConfig, clock: Callable[[], float] = time.monotonic):
        self.cfg = cfg
        self._clock = clock
        self.by_kind: Counter[str] = Counter()
        self.consecutive = 0
        self.restarts = 0
        self._recent: deque[float] = deque()  # times of failed frames within the window
        self._restart_s = -float("inf")

    def failed(self, kind: str) -> bool:
        """Count one failed frame; True when this kind is seen for the first time (log it in full)."""
        first = kind not in self.by_kind
        self.by_kind[kind] += 1
        self.consecutive += 1
        self._mark()
        return first

    def succeeded(self) -> None:
        """A frame went through every stage."""
        self.consecutive = 0

    def restarted(self) -> None:
        """The binding was restarted with fresh stage state."""
        self.restarts += 1
        self.consecutive = 0
        self._restart_s = self._clock()

    @property
    def must_restart(self) -> bool:
        """So many consecutive frames failed that the stage state itself is suspect."""
        return self.consecutive >= self.cfg.restart_after_failures

    @property
    def degraded(self) -> bool:
        """degraded_failures or more failed frames, or a restart, within the last degraded_window_s."""
        self._expire()
        return (len(self._recent) >= self.cfg.degraded_failures
                or self._clock() - self._restart_s <= self.cfg.degraded_window_s)

    def _mark(self) -> None:
        self._recent.append(self._clock())
        self._expire()

    def _expire(self) -> None:
        horizon = self._clock() - self.cfg.degraded_window_s
        while self._recent and self._recent[0] < horizon:
            self._recent.popleft()

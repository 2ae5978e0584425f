"""Latency statistics over a sliding window, for Status."""

from __future__ import annotations

import numpy as np


class LatencyWindow:
    """The last `size` durations in milliseconds; percentiles on demand."""

    def __init__(self, size: int = 1024):
        self._values = np.zeros(size)
        self._n = 0

    def add(self, ms: float) -> None:
        self._values[self._n % len(self._values)] = ms
        self._n += 1

    def summary(self) -> dict[str, float]:
        """p50/p99/max over the window, plus the total count ever seen."""
        if self._n == 0:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0, "count": 0}
        window = self._values[: min(self._n, len(self._values))]
        p50, p99 = np.percentile(window, [50, 99])
        return {"p50": round(float(p50), 4), "p99": round(float(p99), 4), "max": round(float(window.max()), 4),
                "count": self._n}

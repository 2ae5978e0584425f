"""Calibration of p_closed: temperature scaling (Guo et al. 2017), expected calibration error, reliability."""

from __future__ import annotations

import numpy as np

__all__ = ["logit", "scale", "fit_temperature", "ece", "reliability", "foreground_range"]


def logit(p: np.ndarray) -> np.ndarray:
    """log(p / (1 − p)), clipped away from 0 and 1 (the two-class softmax's logit difference)."""
    p = np.clip(np.asarray(p, np.float64), 1e-7, 1 - 1e-7)
    return np.log(p / (1 - p))


def scale(p: np.ndarray, temperature: float) -> np.ndarray:
    """Temperature-scaled p_closed: sigmoid(logit(p) / T)."""
    return 1.0 / (1.0 + np.exp(-logit(p) / temperature))


def fit_temperature(p: np.ndarray, labels: np.ndarray) -> float:
    """The T in [0.25, 8] minimizing the negative log-likelihood of labels (0/1) under scale(p, T)."""
    z, y = logit(p), np.asarray(labels, np.float64)
    best, best_nll = 1.0, np.inf
    for t in np.geomspace(0.25, 8.0, 241):
        q = np.clip(1.0 / (1.0 + np.exp(-z / t)), 1e-12, 1 - 1e-12)
        nll = -np.mean(y * np.log(q) + (1 - y) * np.log(1 - q))
        if nll < best_nll:
            best, best_nll = float(t), nll
    return best


def reliability(p: np.ndarray, labels: np.ndarray, bins: int = 10) -> list[tuple[float, float, int]]:
    """Per equal-width bin of confidence max(p, 1 − p) over [0.5, 1]: (mean confidence, accuracy, count)."""
    p, y = np.asarray(p, np.float64), np.asarray(labels)
    conf = np.maximum(p, 1 - p)
    right = (p >= 0.5) == (y == 1)
    edges = np.linspace(0.5, 1.0, bins + 1)
    idx = np.clip(np.digitize(conf, edges[1:-1]), 0, bins - 1)
    return [(float(conf[idx == b].mean()), float(right[idx == b].mean()), int((idx == b).sum()))
            for b in range(bins) if (idx == b).any()]


def ece(p: np.ndarray, labels: np.ndarray, bins: int = 10) -> float:
    """Expected calibration error: count-weighted |accuracy − confidence| over the reliability bins."""
    rows = reliability(p, labels, bins)
    n = sum(c for _, _, c in rows)
    return float(sum(c * abs(a - m) for m, a, c in rows) / n) if n else 0.0


def foreground_range(images: np.ndarray, share: float = 0.005) -> tuple[float, float]:
    """The [share, 1 − share] quantiles of the crops' foreground fraction (nonzero pixels)."""
    fg = (np.asarray(images).reshape(len(images), -1) > 0).mean(1)
    return float(np.quantile(fg, share)), float(np.quantile(fg, 1 - share))

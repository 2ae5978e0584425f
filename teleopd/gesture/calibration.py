"""Calibration of the MCCNN's probabilities: temperature scaling and expected calibration error."""

from __future__ import annotations

import numpy as np

__all__ = ["fit_temperature", "expected_calibration_error", "scaled"]


def scaled(probs: np.ndarray, temperature: float) -> np.ndarray:
    """softmax(logits / T) from softmax(logits): p^(1/T), renormalized (rows are windows)."""
    logp = np.log(np.clip(np.asarray(probs, np.float64), 1e-300, 1.0)) / temperature
    logp -= logp.max(axis=-1, keepdims=True)
    p = np.exp(logp)
    return p / p.sum(axis=-1, keepdims=True)


def fit_temperature(probs: np.ndarray, labels: np.ndarray, lo: float = 0.05, hi: float = 20.0) -> float:
    """The temperature minimizing the negative log-likelihood of labels (Guo et al. 2017), by golden section."""
    labels = np.asarray(labels, np.int64)

    def nll(t: float) -> float:
        return float(-np.mean(np.log(scaled(probs, t)[np.arange(len(labels)), labels] + 1e-300)))

    # NLL is unimodal in log T: a golden-section search on it needs no optimizer dependency.
    a, b = np.log(lo), np.log(hi)
    g = (np.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = nll(np.exp(c)), nll(np.exp(d))
    for _ in range(60):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = nll(np.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = nll(np.exp(d))
    return float(np.exp(0.5 * (a + b)))


def expected_calibration_error(confidence: np.ndarray, correct: np.ndarray, bins: int = 10) -> float:
    """ECE: Σ_bins (n_bin / n) · |accuracy − mean confidence|, equal-width confidence bins on [0, 1]."""
    confidence = np.asarray(confidence, np.float64)
    correct = np.asarray(correct, bool)
    if len(confidence) == 0:
        return float("nan")
    which = np.minimum((confidence * bins).astype(int), bins - 1)
    ece = 0.0
    for k in range(bins):
        m = which == k
        if m.any():
            ece += m.mean() * abs(correct[m].mean() - confidence[m].mean())
    return float(ece)

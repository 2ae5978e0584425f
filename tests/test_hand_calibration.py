"""Calibration helpers: temperature fitting recovers a known temperature; ECE measures miscalibration."""

import numpy as np
import pytest

from teleopd.hand.calibration import ece, fit_temperature, foreground_range, reliability, scale


def _overconfident(n=20000, t=2.5, seed=0):
    """Labels drawn from calibrated probabilities q, and p = q sharpened by temperature t."""
    rng = np.random.default_rng(seed)
    z = rng.normal(0, 2.0, n)
    q = 1 / (1 + np.exp(-z))
    y = (rng.random(n) < q).astype(int)
    p = 1 / (1 + np.exp(-z * t))
    return p, y, q


def test_fit_temperature_recovers_the_sharpening():
    """An output sharpened by T = 2.5 is fitted back to T ≈ 2.5."""
    p, y, _ = _overconfident()
    assert fit_temperature(p, y) == pytest.approx(2.5, rel=0.1)


def test_ece_drops_after_scaling():
    """The overconfident output has a clearly larger ECE than its temperature-scaled version."""
    p, y, q = _overconfident()
    t = fit_temperature(p, y)
    assert ece(p, y) > 0.05
    assert ece(scale(p, t), y) < 0.02
    assert ece(q, y) < 0.02  # the true probabilities are calibrated


def test_reliability_bins_count_every_sample():
    """Bins cover [0.5, 1] and their counts add up."""
    p, y, _ = _overconfident(1000)
    rows = reliability(p, y, bins=10)
    assert sum(c for _, _, c in rows) == 1000
    assert all(0.5 <= m <= 1.0 and 0.0 <= a <= 1.0 for m, a, _ in rows)


def test_foreground_range_brackets_the_crops():
    """The range holds 99 % of the crops' foreground fractions."""
    rng = np.random.default_rng(0)
    imgs = (rng.random((2000, 50, 50)) < rng.uniform(0.1, 0.6, (2000, 1, 1))).astype(np.float32)
    lo, hi = foreground_range(imgs)
    fg = (imgs.reshape(2000, -1) > 0).mean(1)
    assert 0.98 <= ((fg >= lo) & (fg <= hi)).mean() <= 1.0 and 0.05 < lo < hi < 0.65

"""Domain randomization of raw depth windows (teleopd_train.hand.randomize)."""

from dataclasses import replace

import numpy as np

from teleopd_train.hand.randomize import DepthRandomization, randomize

ALL = DepthRandomization(p_each=1.0)
OFF = DepthRandomization(p_each=0.0)


def window():
    """A hand-like square at 2 m in front of a wall at 3 m, 96×96 mm readings."""
    w = np.full((96, 96), 3000, np.uint16)
    w[30:66, 30:66] = 2000
    return w


def test_off_changes_nothing():
    """With every effect off the window and the scale come back unchanged."""
    out, scale = randomize(window(), np.random.default_rng(0), OFF)
    assert np.array_equal(out, window()) and scale == 1.0


def test_same_generator_same_result():
    """A window randomized twice with the same seed is the same window."""
    a = randomize(window(), np.random.default_rng([3, 7]), ALL)
    b = randomize(window(), np.random.default_rng([3, 7]), ALL)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_noise_grows_with_depth():
    """Depth noise σ0 + k·z² is larger on the wall (3 m) than on the hand (2 m)."""
    only_noise = replace(OFF, p_each=1.0, blur_px=(0.0, 0.0), morph_px=(0, 0), flying_p=(0, 0), edge_dropout_p=(0, 0),
                         quant_c=(0, 0), dropout_p=(0, 0), holes=(0, 0), scale=(1, 1),
                         noise_sigma0_mm=(0, 0), noise_k_mm=(8, 8), noise_corr_px=(0, 0))
    out, _ = randomize(window(), np.random.default_rng(1), only_noise)
    diff = out.astype(np.float32) - window()
    assert 60 < diff[:20].std() < 85  # wall: σ = 8·9 = 72 mm
    assert 25 < diff[35:60, 35:60].std() < 40  # hand: σ = 8·4 = 32 mm


def test_effects_stay_valid_depth():
    """Every randomized window is uint16 mm with holes as 0 and a scale within its range."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        out, scale = randomize(window(), rng, ALL)
        assert out.dtype == np.uint16 and out.shape == (96, 96)
        assert ALL.scale[0] <= scale <= ALL.scale[1]
        assert out[out > 0].min() > 1000 and out.max() < 5000

"""The sensor model's statistics match its stated parameters."""

import numpy as np
import pytest

from teleopd.sim import Sensor
from teleopd.sim.noise import apply_noise


@pytest.mark.parametrize("z", [0.9, 1.5, 2.5, 3.5])
def test_axial_noise_std_within_20_percent_of_model(z):
    s = Sensor(edge_dropout_p=0.0, hole_p=0.0)
    rng = np.random.default_rng(int(z * 100))
    ideal = np.full((240, 320), z, dtype=np.float32)
    err = []
    for _ in range(4):
        mm = apply_noise(ideal, s, rng).astype(np.float64)
        err.append(mm[mm > 0] - 1000 * z)
    err = np.concatenate(err)
    model = 1000 * s.sigma_z(z)
    assert abs(err.std() - model) <= 0.2 * model, (err.std(), model)
    assert abs(err.mean()) <= 0.2 * model + 0.5  # unbiased (up to rounding to mm)


def test_depth_is_quantized_in_eighth_pixel_disparity_steps():
    s = Sensor(hole_p=0.0)
    mm = apply_noise(np.full((60, 80), 3.0, np.float32), s, np.random.default_rng(0))
    disp8 = 1000 * s.fb * s.subpixel / mm[mm > 0]
    assert np.abs(disp8 - np.rint(disp8)).max() < 0.05  # only the mm rounding is left
    assert len(np.unique(mm[mm > 0])) < 12  # a handful of levels ~ 26 mm apart at 3 m


def test_range_limits_read_zero():
    s = Sensor()
    rng = np.random.default_rng(0)
    assert (apply_noise(np.full((10, 10), 0.5, np.float32), s, rng) == 0).all()
    assert (apply_noise(np.full((10, 10), 4.6, np.float32), s, rng) == 0).all()
    assert (apply_noise(np.full((10, 10), np.inf, np.float32), s, rng) == 0).all()


def test_edges_drop_out_at_about_the_configured_rate():
    s = Sensor(edge_jitter_p=0.0, edge_dropout_p=0.3, hole_p=0.0, thin_px=0)
    z = np.full((200, 200), 3.0, np.float32)
    z[:, :100] = 2.0  # a vertical step: the foreground is on the left, so no shadow band
    rng = np.random.default_rng(0)
    drops = []
    for _ in range(10):
        mm = apply_noise(z, s, rng)
        drops.append((mm[:, 99:101] == 0).mean())
    assert abs(np.mean(drops) - 0.3) < 0.05
    interior = apply_noise(z, s, rng)[:, 10:90]
    assert (interior > 0).all()


def test_noise_is_partly_spatially_correlated():
    s = Sensor(edge_dropout_p=0.0, hole_p=0.0)
    mm = apply_noise(np.full((240, 320), 2.5, np.float32), s, np.random.default_rng(0)).astype(float) - 2500
    lag1 = np.corrcoef(mm[:, :-1].ravel(), mm[:, 1:].ravel())[0, 1]
    far = np.corrcoef(mm[:, :-8].ravel(), mm[:, 8:].ravel())[0, 1]
    assert 0.15 < lag1 < 0.6 and abs(far) < 0.05
    white = apply_noise(np.full((240, 320), 2.5, np.float32), Sensor(noise_corr=0.0, hole_p=0.0),
                        np.random.default_rng(0)).astype(float)
    assert abs(np.corrcoef(white[:, :-1].ravel(), white[:, 1:].ravel())[0, 1]) < 0.05


def test_gap_fill_merges_narrow_gaps_only():
    z = np.full((40, 60), 3.0, np.float32)
    z[:, 10:20] = 2.0
    z[:, 22:32] = 2.0  # a 2 px gap between two foreground bars
    z[:, 40:50] = 2.0  # 8 px away from the second bar
    s = Sensor(gap_fill_px=3, edge_jitter_p=0.0, edge_dropout_p=0.0, hole_p=0.0, noise_corr=0.0)
    mm = apply_noise(z, s, np.random.default_rng(0))
    assert (np.abs(mm[5:35, 20:22].astype(int) - 2000) < 30).all()  # filled with foreground
    assert (np.abs(mm[5:35, 34:38].astype(int) - 2000) > 300).all()  # a wide gap stays background (or shadow)
    off = apply_noise(z, Sensor(edge_jitter_p=0.0, edge_dropout_p=0.0, hole_p=0.0), np.random.default_rng(0))
    assert not (np.abs(off[5:35, 20:22].astype(int) - 2000) < 30).all()

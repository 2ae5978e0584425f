"""Sensor profiles: each real camera's resolution, intrinsics and the signature of its noise model."""

import numpy as np
import pytest

from teleopd.sim import Person, Pose, Scene, Sensor, Subject, render_frame
from teleopd.sim.noise import apply_noise
from teleopd.sim.raycast import PERSON_BASE
from teleopd.sim.profiles import PROFILES, profile

SPECS = {  # name: (width, height, fx, kind)
    "kinect_v1": (640, 480, 580.0, "structured_light"),
    "realsense_d435": (848, 480, 425.0, "active_stereo"),
    "azure_kinect_nfov": (640, 576, 504.0, "tof"),
}


def quiet(name, **kw):
    """The profile without random holes or edge effects (to measure one artefact at a time)."""
    import dataclasses

    base = dict(hole_p=0.0, edge_dropout_p=0.0, speckle_frac=0.0, flying_p=0.0)
    base.update(kw)
    return dataclasses.replace(profile(name), **base)


@pytest.mark.parametrize("name", sorted(SPECS))
def test_profile_resolution_and_intrinsics(name):
    """Each profile renders frames of its camera's size and reports its intrinsics."""
    w, h, fx, kind = SPECS[name]
    s = profile(name)
    assert (s.width, s.height, s.kind, s.name) == (w, h, kind, name)
    assert s.fx == pytest.approx(fx) and s.fy == pytest.approx(fx)
    assert s.intrinsics["cx"] == pytest.approx((w - 1) / 2) and s.intrinsics["cy"] == pytest.approx((h - 1) / 2)
    f = render_frame(Scene(people=[Person(Subject(), Pose(z=2.0))]), s, np.random.default_rng(0))
    assert f.depth.shape == (h, w) and f.depth.dtype == np.uint16
    person = f.labels >= PERSON_BASE
    assert person.sum() > 5000 and (f.depth[person] > 0).mean() > 0.8  # the person at 2 m reads


def test_unknown_profile_names_the_known_ones():
    """A wrong name is a clear error listing the profiles."""
    with pytest.raises(ValueError, match="realsense_d435"):
        profile("kinect_v3")


def test_kinect_v1_profile_is_the_default_sensor_bit_for_bit():
    """The default profile reproduces the simulator's Kinect v1 frames exactly."""
    scene = Scene(people=[Person(Subject(), Pose(z=2.2))])
    a = render_frame(scene, PROFILES["kinect_v1"], np.random.default_rng(5)).depth
    b = render_frame(scene, Sensor(), np.random.default_rng(5)).depth
    assert np.array_equal(a, b)


def _spread(sensor, z, albedo=None, reps=3):
    rng = np.random.default_rng(int(z * 100))
    ideal = np.full((200, 240), z, dtype=np.float32)
    err = []
    for _ in range(reps):
        mm = apply_noise(ideal, sensor, rng, (300, 100), albedo).astype(np.float64)
        err.append(mm[mm > 0] - 1000 * z)
    return np.concatenate(err)


@pytest.mark.parametrize("z", [1.0, 2.0, 3.0])
def test_stereo_noise_matches_z_squared_model(z):
    """Active stereo: the depth spread is z²·σ_d/(f·b) (within 20 %), unbiased."""
    s = quiet("realsense_d435")
    err = _spread(s, z)
    model = 1000 * s.sigma_z(z)
    assert abs(err.std() - model) <= 0.2 * model + 0.3, (err.std(), model)
    assert abs(err.mean()) <= 0.2 * model + 0.5


def test_stereo_noise_grows_quadratically():
    """Active stereo: tripling the distance multiplies the spread by about nine."""
    s = quiet("realsense_d435")
    ratio = _spread(s, 3.0).std() / _spread(s, 1.0).std()
    assert 7.0 < ratio < 11.5, ratio


def test_stereo_fattens_foreground_into_background():
    """Active stereo: a near box reads ~fatten_px wider on its unoccluded side than it is."""
    s = quiet("realsense_d435", disparity_sigma_px=0.0)
    z = np.full((100, 300), 3.0, np.float32)
    z[20:80, 100:200] = 1.5
    mm = apply_noise(z, s, np.random.default_rng(0), (300, 100)).astype(int)
    row = mm[50]
    fg = np.flatnonzero(np.abs(row - 1500) < 50)
    assert fg.max() == 199 + s.fatten_px  # grows to the right (the occlusion band is on the left)
    assert (row[fg.min() - 5: fg.min()] == 0).all()  # occlusion band beside the left edge


def test_stereo_left_border_band_is_fb_over_z_wide():
    """Active stereo: the image's left columns, which the second imager cannot see, read 0."""
    s = quiet("realsense_d435")
    z = 2.0
    mm = apply_noise(np.full((40, 100), z, np.float32), s, np.random.default_rng(0), (0, 0))
    band = int(np.flatnonzero((mm > 0).all(0))[0])
    assert abs(band - s.fb / z) <= 1.5, (band, s.fb / z)


def test_stereo_speckle_holes_are_clustered_at_the_configured_rate():
    """Active stereo: about speckle_frac of a flat wall reads 0, in blobs rather than single pixels."""
    s = quiet("realsense_d435", speckle_frac=0.02)
    holes = apply_noise(np.full((300, 400), 2.0, np.float32), s, np.random.default_rng(1), (300, 0)) == 0
    assert 0.01 < holes.mean() < 0.03
    right = holes[:, 1:][holes[:, :-1]].mean()  # P(hole | left neighbour is a hole)
    assert right > 0.5


def test_tof_noise_matches_model_and_weak_returns_are_noisier():
    """ToF: spread (a + b z) at albedo 1, larger by 1/sqrt(albedo) on a darker surface."""
    s = quiet("azure_kinect_nfov")
    for z in (1.0, 2.5):
        model = 1000 * s.sigma_z(z)
        assert abs(_spread(s, z).std() - model) <= 0.2 * model + 0.3
    dark = _spread(s, 1.0, np.full((200, 240), 0.25, np.float32)).std()
    assert dark == pytest.approx(2 * 1000 * s.sigma_z(1.0), rel=0.25)


def test_tof_low_reflectance_drops_out():
    """ToF: a dark material (albedo 0.05) at 2 m mostly reads 0, skin (0.6) does not."""
    s = quiet("azure_kinect_nfov")
    z = np.full((60, 80), 2.0, np.float32)
    rng = np.random.default_rng(0)
    assert (apply_noise(z, s, rng, albedo=np.full(z.shape, 0.05, np.float32)) == 0).mean() > 0.8
    assert (apply_noise(z, s, rng, albedo=np.full(z.shape, 0.6, np.float32)) == 0).mean() < 0.01


def test_tof_range_cut():
    """ToF: nothing beyond 3.86 m or nearer than 0.5 m reads (no wrapped readings)."""
    s = quiet("azure_kinect_nfov")
    rng = np.random.default_rng(0)
    assert (apply_noise(np.full((20, 20), 4.2, np.float32), s, rng) == 0).all()
    assert (apply_noise(np.full((20, 20), 0.4, np.float32), s, rng) == 0).all()
    assert (apply_noise(np.full((20, 20), 3.5, np.float32), s, rng) > 0).mean() > 0.95


def test_tof_multipath_pulls_rims_of_a_near_object_back():
    """ToF: pixels of a near patch next to a farther surface read farther; its interior does not."""
    s = quiet("azure_kinect_nfov", tof_sigma_a_mm=0.0, tof_sigma_b_mm=0.0)
    z = np.full((120, 120), 1.6, np.float32)
    z[30:90, 30:90] = 1.2
    mm = apply_noise(z, s, np.random.default_rng(0)).astype(float)
    rim = mm[40:80, 31] - 1200
    inner = mm[40:80, 60] - 1200
    assert rim.mean() > 10 and abs(inner.mean()) < 1.0


def test_tof_flying_pixels_lie_between_the_surfaces():
    """ToF: some edge pixels read depths strictly between foreground and background."""
    s = quiet("azure_kinect_nfov", flying_p=0.5, multipath_gain=0.0, tof_sigma_a_mm=0.0, tof_sigma_b_mm=0.0)
    z = np.full((100, 100), 3.0, np.float32)
    z[:, :50] = 1.5
    mm = apply_noise(z, s, np.random.default_rng(0)).astype(int)
    edge = mm[:, 49:51].ravel()
    between = ((edge > 1550) & (edge < 2950)).mean()
    assert 0.1 < between < 0.6
    assert not ((mm[:, 10:40] > 1550) & (mm[:, 10:40] < 2950)).any()

"""Geometry of the synthetic Kinect: solids render at the right depth and where the skeleton says."""

import math

import numpy as np
import pytest

from teleopd.sim import ArmPose, HandPose, Person, Pose, Scene, Sensor, Subject, render_frame
from teleopd.sim.noise import shadow_mask
from teleopd.sim.raycast import RIGHT_HAND, WALL, Primitives, person_label, render


def test_plane_at_known_distance_renders_its_depth():
    s = Sensor()
    p = Primitives(planes=[(np.array([0.0, 0.0, 1.0]), 2.0, WALL)])
    z, lab = render(p, s)
    assert np.allclose(z, 2.0, atol=1e-5)
    assert (lab == WALL).all()


@pytest.mark.parametrize("z0", [1.0, 2.5, 3.7])
def test_sphere_box_ellipsoid_front_depth_and_size(z0):
    s = Sensor()
    r = 0.1
    c = np.array([0.0, 0.0, z0])
    round_w = 2 * s.fx * r / math.sqrt(z0 * z0 - r * r)  # tangent cone of a sphere
    box_w = 2 * s.fx * r / (z0 - r)  # the near face
    for prims, expect in (
        (Primitives(capsules=[(c, c, r, 5)]), round_w),
        (Primitives(ellipsoids=[(c, np.eye(3), np.array([r, r, r]), 5)]), round_w),
        (Primitives(boxes=[(c, np.eye(3), np.array([r, r, r]), 5)]), box_w),
    ):
        z, lab = render(prims, s)
        # The ray through the image centre (319.5, 239.5) falls between pixels; the 4 centre pixels
        # are within 0.9 mm of the front point at these distances.
        centre = z[239:241, 319:321]
        assert np.allclose(centre, z0 - r, atol=1e-3), centre
        # Width of the silhouette along the centre row.
        width = np.isfinite(z[240]).sum()
        assert abs(width - expect) <= 1.5


def test_capsule_hits_lie_on_its_surface_and_misses_stay_outside():
    rng = np.random.default_rng(1)
    s = Sensor()
    X, Y, _ = s.rays()
    for _ in range(20):
        a = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(1.0, 3.0)])
        b = a + rng.normal(0, 0.2, 3)
        r = float(rng.uniform(0.01, 0.08))
        z, _ = render(Primitives(capsules=[(a, b, r, 3)]), s)
        v, u = np.nonzero(np.isfinite(z))
        assert len(v) > 0
        pts = np.stack([X[v, u] * z[v, u], Y[v, u] * z[v, u], z[v, u]], -1)
        assert np.abs(_seg_dist(pts, a, b) - r).max() < 2e-4
        # Pixels next to the silhouette that missed: their rays pass farther than r from the axis.
        miss = ~np.isfinite(z)
        ring = miss & (np.roll(~miss, 1, 0) | np.roll(~miss, -1, 0) | np.roll(~miss, 1, 1) | np.roll(~miss, -1, 1))
        v, u = np.nonzero(ring)
        rays = np.stack([X[v, u], Y[v, u], np.ones_like(X[v, u])], -1)
        assert (_ray_seg_dist(rays, a, b) > r - 1e-4).all()


def _seg_dist(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _ray_seg_dist(rays, a, b, n=400):
    # Sample the segment densely; distance of each sample to each ray, minimum over samples.
    ts = np.linspace(0, 1, n)[:, None]
    seg = a + ts * (b - a)  # (n, 3)
    d = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    proj = seg @ d.T  # (n, m)
    dist2 = (seg ** 2).sum(1)[:, None] - proj ** 2
    return np.sqrt(np.maximum(dist2, 0)).min(0)


def _reaching_scene(z=2.0, yaw=0.0):
    subj = Subject()
    arm = ArmPose(np.array([0.45, -0.05, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
                  HandPose.sample(np.random.default_rng(0), "open"))
    return Scene(people=[Person(subj, Pose(z=z, yaw=yaw, right=arm))], back_wall_z=4.5)


@pytest.mark.parametrize("z", [1.5, 2.5, 3.5])
def test_projected_skeleton_hand_lands_on_hand_pixels_nearer_than_torso(z):
    s = Sensor()
    rng = np.random.default_rng(0)
    f = render_frame(_reaching_scene(z), s, rng)
    J = f.joints[0]
    u, v = (int(round(c)) for c in s.project(J["hand_right"]))
    patch = f.labels[v - 2:v + 3, u - 2:u + 3]
    assert (patch == person_label(0, RIGHT_HAND)).mean() > 0.5
    hand_mm = f.depth[v - 2:v + 3, u - 2:u + 3]
    hand_mm = hand_mm[hand_mm > 0]
    assert hand_mm.size > 0
    assert np.median(hand_mm) < 1000 * J["spine"][2] - 200  # the reaching hand is well in front of the torso
    # The reported depth there agrees with the true hand joint to within the hand's thickness.
    assert abs(np.median(hand_mm) - 1000 * J["hand_right"][2]) < 40


def test_users_right_hand_is_on_the_image_left():
    s = Sensor()
    f = render_frame(Scene(people=[Person(Subject(), Pose(z=2.5))]), s, np.random.default_rng(0))
    J = f.joints[0]
    assert s.project(J["hand_right"])[0] < s.project(J["hand_left"])[0]
    assert J["hand_right"][0] < J["hand_left"][0]
    assert J["head"][1] < J["hip_center"][1] < J["foot_left"][1]  # y down


def test_ir_shadow_band_left_of_foreground_with_expected_width():
    s = Sensor()
    z_fg, z_bg = 1.2, 3.0
    p = Primitives(planes=[(np.array([0.0, 0.0, 1.0]), z_bg, WALL)],
                   boxes=[(np.array([0.0, 0.0, z_fg + 0.05]), np.eye(3), np.array([0.15, 0.15, 0.05]), 5)])
    z, _ = render(p, s)
    sh = shadow_mask(z, s)
    row = sh[240]
    fg = np.flatnonzero(np.isfinite(z[240]) & (z[240] < 2))
    band = np.flatnonzero(row)
    assert band.size and band.max() < fg.min()  # entirely on the image-left side of the box
    expect = s.fb * (1 / z_fg - 1 / z_bg)
    assert abs(band.size - expect) <= 2
    assert band.max() == fg.min() - 1  # adjacent to the box's left edge

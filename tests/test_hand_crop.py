"""Hand crop geometry (paper 1 §3.1) on constructed depth images."""

from dataclasses import replace

import numpy as np
import pytest

from teleopd.config import HandConfig
from teleopd.hand.crop import SIDE, crop_hand, crop_settings, project

K = {"fx": 580.0, "fy": 580.0, "cx": 319.5, "cy": 239.5}
BIN = HandConfig(representation="binarized")
SEG = HandConfig(representation="segmented")


def scene(hand_uv=(400, 200), hand_mm=2000, half=20, wall_mm=3500):
    """A wall with a square "hand" patch of half-size `half` px at `hand_uv`."""
    d = np.full((480, 640), wall_mm, np.uint16)
    u, v = hand_uv
    d[max(0, v - half): v + half, max(0, u - half): u + half] = hand_mm
    return d


def joint_at(u, v, z):
    return ((u - K["cx"]) * z / K["fx"], (v - K["cy"]) * z / K["fy"], z)


def test_projection_and_window_size_follow_k_over_d():
    crop = crop_hand(scene(), K, joint_at(400, 200, 2.0))
    assert crop.ok and crop.reason == ""
    assert crop.pixel == (400, 200)
    assert crop.depth_m == pytest.approx(2.0)
    half = round(62.0 / 2.0)  # L = K / d with d in metres
    assert crop.box == (400 - half, 200 - half, 400 + half, 200 + half)
    assert crop.image.shape == (SIDE, SIDE) and crop.image.dtype == np.float32


def test_nearer_hand_gets_a_larger_window():
    near = crop_hand(scene(hand_mm=1000), K, joint_at(400, 200, 1.0))
    far = crop_hand(scene(hand_mm=3000, wall_mm=4000), K, joint_at(400, 200, 3.0))
    assert near.box[2] - near.box[0] == 2 * 62 and far.box[2] - far.box[0] == 2 * 21


def test_binarized_keeps_only_the_nearest_slab():
    crop = crop_hand(scene(half=15), K, joint_at(400, 200, 2.0), BIN)  # patch 30 px inside a 62 px window
    img = crop.image
    assert set(np.unique(img[[0, -1], :])) == {0.0}  # wall is background
    assert img[SIDE // 2, SIDE // 2] == 1.0
    assert img.mean() == pytest.approx((30 / 62) ** 2, abs=0.03)


def test_segmented_encodes_relative_depth():
    d = scene(half=15)
    d[200:215, 385:415] = 2100  # lower half of the hand 10 cm further
    crop = crop_hand(d, K, joint_at(400, 195, 2.0), HandConfig(representation="segmented"))
    img = crop.image
    assert img.max() == pytest.approx(1.0)
    assert 0.3 < img[SIDE // 2 + 8, SIDE // 2] < 0.6 and img[0, 0] == 0.0


def test_occluder_in_front_of_the_hand_does_not_take_the_slab():
    d = scene(half=15)
    d[222:231, 370:431] = 1500  # a box edge 50 cm in front of the hand, across the window's bottom
    paper = HandConfig(representation="binarized", occluder_margin_mm=0, surface_step_mm=0)
    lost = crop_hand(d, K, joint_at(400, 200, 2.0), paper)
    assert lost.image[SIDE // 2, SIDE // 2] == 0.0  # D_min over the window: the box is the slab, the hand is lost
    for cfg in (BIN, replace(paper, occluder_margin_mm=200), replace(paper, surface_step_mm=50)):
        crop = crop_hand(d, K, joint_at(400, 200, 2.0), cfg)  # each measure alone keeps the hand
        assert crop.image[SIDE // 2, SIDE // 2] == 1.0 and crop.image[-3:, :].max() == 0.0
        assert crop.image.mean() == pytest.approx((30 / 62) ** 2, abs=0.03)


def test_surface_step_separates_an_occluder_within_the_margin():
    d = scene(half=15)
    d[222:231, 370:431] = 1900  # 10 cm in front of the hand: inside the margin, but not connected to it
    crop = crop_hand(d, K, joint_at(400, 200, 2.0), BIN)
    assert crop.image[SIDE // 2, SIDE // 2] == 1.0 and crop.image[-3:, :].max() == 0.0
    joined = crop_hand(d, K, joint_at(400, 200, 2.0), replace(BIN, surface_step_mm=0))
    assert joined.image[-3:, :].max() == 1.0  # without the flood fill the nearer box joins the slab


def test_border_hand_is_zero_padded():
    crop = crop_hand(scene(hand_uv=(5, 3)), K, joint_at(5, 3, 2.0), BIN)
    assert crop.ok and crop.box[0] < 0 and crop.box[1] < 0
    assert crop.image[:10, :10].max() == 0.0  # padding outside the image is background
    assert crop.image[SIDE // 2, SIDE // 2] == 1.0


def test_missing_depth_at_hand_pixel_uses_the_neighbourhood():
    d = scene()
    d[198:203, 398:403] = 0  # a hole under the joint
    crop = crop_hand(d, K, joint_at(400, 200, 2.0))
    assert crop.ok and crop.depth_m == pytest.approx(2.0)


@pytest.mark.parametrize(
    "depth_mm,joint,reason",
    [
        (np.zeros((480, 640), np.uint16), joint_at(400, 200, 2.0), "no_depth"),
        (scene(hand_mm=300), joint_at(400, 200, 0.3), "too_near"),
        (scene(hand_mm=5000, wall_mm=6000), joint_at(400, 200, 5.0), "too_far"),
        (scene(), joint_at(700, 200, 2.0), "outside_image"),
        (scene(), (0.1, 0.0, -1.0), "behind_sensor"),
        (scene(), None, "no_body"),
    ],
)
def test_unknown_reasons(depth_mm, joint, reason):
    crop = crop_hand(depth_mm, K, joint)
    assert not crop.ok and crop.reason == reason and crop.mono8() is None


def test_mono8_for_debug_publishing():
    m = crop_hand(scene(), K, joint_at(400, 200, 2.0), BIN).mono8()
    assert m.dtype == np.uint8 and m.shape == (SIDE, SIDE) and m.max() == 255


def test_project_matches_pinhole():
    assert project((0.0, 0.0, 1.0), K) == (K["cx"], K["cy"])


# --- on frames rendered by the synthetic Kinect -------------------------------------------------


@pytest.fixture(scope="module")
def rendered():
    """Frames of pick_and_place (seed 0) with the hand over the table: (frame, truth)."""
    from teleopd.sim import Scene, Sensor, SkeletonModel, render_frame
    from teleopd.sim.scenarios import steps, truth_of

    sensor, rng = Sensor(), np.random.default_rng(0)
    skel = SkeletonModel(rng)
    out = []
    for i, step in enumerate(steps("pick_and_place", 0)):
        if i > 150:
            break
        if 45 <= i <= 150 and i % 15 == 0:  # render only these: the steps are pure scene descriptions
            scene = Scene(**{**step.stage.__dict__, "people": step.people})
            frame = render_frame(scene, sensor, rng, skel, moving_boxes=step.extra_boxes)
            out.append((frame, truth_of(step, frame, skel)))
    return out


def test_crop_on_rendered_frames_frames_the_true_hand(rendered):
    from teleopd.sim import Sensor
    from teleopd.sim.raycast import RIGHT_HAND, person_label

    intr = Sensor().intrinsics
    assert len(rendered) >= 6
    for frame, _ in rendered:
        hand = frame.joints[0]["hand_right"]
        crop = crop_hand(frame.depth, intr, hand, BIN)
        assert crop.ok, crop.reason
        u, v = project(hand, intr)
        x0, y0, x1, y1 = crop.box
        assert abs((x0 + x1) / 2 - u) <= 1 and abs((y0 + y1) / 2 - v) <= 1  # centred on the projection
        assert abs(crop.depth_m - hand[2]) < 0.08  # the hand surface, not the body or the wall
        assert x1 - x0 == 2 * round(62.0 / crop.depth_m)
        hand_px = np.argwhere(frame.labels == person_label(0, RIGHT_HAND))
        inside = ((hand_px[:, 1] >= x0) & (hand_px[:, 1] < x1) & (hand_px[:, 0] >= y0) & (hand_px[:, 0] < y1))
        assert inside.mean() > 0.9  # K = 62 covers the whole hand
        assert crop.image[SIDE // 2, SIDE // 2] > 0.5  # the hand pixel is foreground


def test_crop_follows_the_reported_skeleton(rendered):
    from teleopd.sim import Sensor

    intr = Sensor().intrinsics
    for frame, gt in rendered:
        body = next(b for b in frame.bodies if b["body_id"] == gt["body_id"])
        crop = crop_hand(frame.depth, intr, body["joints"]["hand_right"])
        assert crop.pixel == tuple(int(round(c)) for c in project(body["joints"]["hand_right"], intr))


def test_a_projection_that_overflows_is_outside_the_image():
    """Finite but absurd intrinsics and joint (the projection overflows to inf): outside_image, no exception."""
    depth = np.full((5, 7), 1500, np.uint16)
    crop = crop_hand(depth, {"fx": 1e308, "fy": 1e308, "cx": 1.0, "cy": 1e-300}, (1e10, 1e10, 0.5))
    assert not crop.ok and crop.reason == "outside_image"


# --- metric window: L = fx·S/d with each frame's own intrinsics ---------------------------------


@pytest.mark.parametrize("name", ["kinect_v1", "realsense_d435", "azure_kinect_nfov"])
def test_window_covers_the_same_metric_size_at_every_sensor_profile(name):
    """The crop window spans 2·S = 2·62/580 m at the hand whatever the camera's focal length."""
    from teleopd.sim.profiles import profile

    s = profile(name)
    depth = np.full((s.height, s.width), 2000, np.uint16)
    crop = crop_hand(depth, s.intrinsics, (0.05, -0.02, 2.0), BIN)
    x0, y0, x1, y1 = crop.box
    side_m = (x1 - x0) * 2.0 / s.fx
    assert abs(side_m - 2 * 62.0 / 580.0) <= 2 * 2.0 / s.fx  # up to rounding L to whole pixels
    assert (y1 - y0) == (x1 - x0)


def test_crop_half_m_equal_to_k_over_580_crops_identically():
    """hand.crop_half_m = 62/580 m is the default crop_k = 62 on every camera."""
    rng = np.random.default_rng(3)
    depth = (1500 + rng.integers(0, 300, (480, 848))).astype(np.uint16)
    intr = {"fx": 425.0, "fy": 425.0, "cx": 423.5, "cy": 239.5}
    a = crop_hand(depth, intr, (0.1, 0.0, 1.6), SEG)
    b = crop_hand(depth, intr, (0.1, 0.0, 1.6), replace(SEG, crop_half_m=62.0 / 580.0))
    assert a.box == b.box and np.array_equal(a.image, b.image)
    assert crop_settings(replace(SEG, crop_half_m=62.0 / 580.0))["crop_k"] == pytest.approx(62.0)


def test_an_absurd_focal_length_is_bad_intrinsics():
    """fx = 1e308 with the hand inside the image: reason bad_intrinsics, no window allocated, no exception."""
    depth = np.full((48, 64), 1500, np.uint16)
    crop = crop_hand(depth, {"fx": 1e308, "fy": 1e308, "cx": 32.0, "cy": 24.0}, (0.0, 0.0, 1.5))
    assert not crop.ok and crop.reason == "bad_intrinsics"


FOREARM = HandConfig(representation="binarized", orient="forearm")


def finger_scene(direction):
    """A 20×20 px palm at (400, 200) with a 6 px wide finger 25 px long pointing along `direction`."""
    d = scene(half=10)
    du, dv = direction
    for t in range(10, 26):
        u, v = 400 + du * t, 200 + dv * t
        d[v - 3: v + 3, u - 3: u + 3] = 2000
    return d


@pytest.mark.parametrize("direction", [(1, 0), (0, 1), (-1, 0)])
def test_forearm_orientation_points_the_forearm_up(direction):
    """With hand.orient = forearm, a finger along the forearm lands at the crop's top whatever its image direction."""
    du, dv = direction
    elbow = joint_at(400 - 100 * du, 200 - 100 * dv, 2.0)  # elbow behind the hand, opposite the finger
    crop = crop_hand(finger_scene(direction), K, joint_at(400, 200, 2.0), FOREARM, elbow)
    top, bottom = crop.image[:SIDE // 2 - 12], crop.image[SIDE // 2 + 10:]  # palm: rows 17-33
    assert top.sum() > 20 and bottom.sum() == 0.0


def test_forearm_orientation_agrees_across_rotations():
    """The oriented crops of one scene rotated by 90° in the image agree up to a pixel at the edges."""
    right = crop_hand(finger_scene((1, 0)), K, joint_at(400, 200, 2.0), FOREARM, joint_at(300, 200, 2.0))
    down = crop_hand(finger_scene((0, 1)), K, joint_at(400, 200, 2.0), FOREARM, joint_at(400, 100, 2.0))
    plain_right = crop_hand(finger_scene((1, 0)), K, joint_at(400, 200, 2.0), BIN)
    plain_down = crop_hand(finger_scene((0, 1)), K, joint_at(400, 200, 2.0), BIN)
    oriented = np.abs(right.image - down.image).mean()  # not 0: the scene's squares are not pixel-symmetric
    assert oriented < 0.03 and np.abs(plain_right.image - plain_down.image).mean() > 2 * oriented


def test_forearm_orientation_without_an_elbow_leaves_the_crop_unrotated():
    """No elbow, or one projecting onto the hand, gives exactly the unrotated crop."""
    d = finger_scene((1, 0))
    plain = crop_hand(d, K, joint_at(400, 200, 2.0), BIN)
    assert np.array_equal(crop_hand(d, K, joint_at(400, 200, 2.0), FOREARM).image, plain.image)
    on_hand = joint_at(400.5, 200, 1.5)
    assert np.array_equal(crop_hand(d, K, joint_at(400, 200, 2.0), FOREARM, on_hand).image, plain.image)


def test_orient_none_ignores_the_elbow():
    """The paper's crop (hand.orient = none) is unchanged by an elbow."""
    d = finger_scene((1, 0))
    a = crop_hand(d, K, joint_at(400, 200, 2.0), BIN)
    b = crop_hand(d, K, joint_at(400, 200, 2.0), BIN, joint_at(300, 250, 2.0))
    assert np.array_equal(a.image, b.image)

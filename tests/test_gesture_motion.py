"""Motion representation (paper 2 eq. 1) on scripted frames."""

import numpy as np
import pytest

from teleopd.gesture.motion import (
    SIZE, BodyBox, Intrinsics, MotionImager, body_box, body_crop, clip_motion_image, motion_image, shadow_weights,
)

K = Intrinsics(580.0, 580.0, 320.0, 240.0)


def test_known_differences_give_known_weights():
    t = 8
    frames = np.zeros((t + 1, 3, t + 1), dtype=np.float32)
    for i in range(1, t + 1):  # difference i is a single change of 1/2 in column i, nowhere else
        frames[i:, 1, i] = 0.5
    m = motion_image(frames, t).astype(np.float64)
    for i in range(1, t + 1):
        assert m[1, i] == round(0.5 * i / t * 255)  # Ws = i/t: the newest difference weighs 1
    assert m[1, 0] == 0 and m[0].sum() == 0 and m[2].sum() == 0


def test_weights_are_i_over_t():
    np.testing.assert_allclose(shadow_weights(4), [0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(shadow_weights(4, 2), [0.75, 1.0])  # a partial window keeps the newest at 1


def test_still_frames_give_black_image():
    frames = np.full((10, SIZE, SIZE), 0.7, dtype=np.float32)
    assert motion_image(frames).max() == 0


def test_sliding_equals_batch_on_every_window():
    rng = np.random.default_rng(0)
    frames = rng.random((30, 6, 6)).astype(np.float32)
    t = 7
    imager = MotionImager(t, size=6)
    for i in range(1, len(frames)):
        imager.push_difference(np.abs(frames[i - 1] - frames[i]))
        lo = max(0, i - t)
        np.testing.assert_array_equal(imager.image(), motion_image(frames[lo:i + 1], t))


def test_sliding_sum_matches_eq1():
    t = 5
    imager = MotionImager(t, size=4)
    for i in range(1, 12):  # difference i has value i everywhere
        imager.push_difference(np.full((4, 4), float(i), dtype=np.float32))
        last = range(max(1, i - t + 1), i + 1)
        expected = sum(d * (t - (i - d)) / t for d in last)
        assert imager.sum()[0, 0] == pytest.approx(expected)


def skeleton(x: float, z: float, hand_dx: float = 0.0) -> dict[str, list[float]]:
    """A rough standing skeleton at lateral x, depth z (camera optical frame, y down)."""
    j = {
        "hip_center": [x, 0.0, z], "spine": [x, -0.1, z], "shoulder_center": [x, -0.45, z], "head": [x, -0.62, z],
        "hand_right": [x + 0.3 + hand_dx, -0.2, z - 0.3],
    }
    return j


def render(j: dict[str, list[float]], shape=(480, 640)) -> np.ndarray:
    """Depth image: a wall at 4 m, a torso block and a hand block at their skeleton depths."""
    d = np.full(shape, 4000, dtype=np.uint16)

    def block(cx, cy, z, half_w, half_h):
        u0, u1 = K.fx * (cx - half_w) / z + K.cx, K.fx * (cx + half_w) / z + K.cx
        v0, v1 = K.fy * (cy - half_h) / z + K.cy, K.fy * (cy + half_h) / z + K.cy
        d[max(0, int(v0)):max(0, int(v1)), max(0, int(u0)):max(0, int(u1))] = int(z * 1000)

    hip, hand = j["hip_center"], j["hand_right"]
    block(hip[0], hip[1] - 0.3, hip[2], 0.18, 0.4)
    block(hand[0], hand[1], hand[2], 0.05, 0.05)
    return d


def test_body_crop_is_invariant_to_position_and_distance():
    crops = []
    for x, z in ((0.0, 2.0), (0.6, 2.0), (-0.3, 3.2)):
        j = skeleton(x, z)
        box = body_box(j)
        crops.append(body_crop(render(j), K, box))
    for c in crops[1:]:
        # same person, other place: the crop differs only by edge pixels of the rasterized blocks
        assert np.mean(np.abs(c - crops[0]) > 0.2) < 0.02
    torso = crops[0][SIZE // 2, SIZE // 2]
    assert 0.2 < torso < 0.8  # body mid-grey; the wall (behind the band) black
    assert crops[0][2, 2] == 0.0


def test_motion_image_of_clip_shows_only_the_moving_hand():
    js = [skeleton(0.2, 2.5, hand_dx=0.03 * i) for i in range(10)]
    m = clip_motion_image([render(j) for j in js], K, js)
    assert m.shape == (SIZE, SIZE) and m.dtype == np.uint8
    moving = m > 20
    assert 0 < moving.sum() < 0.1 * m.size  # only the hand's trail, not the body silhouette


def test_no_skeleton_means_no_window():
    imager = MotionImager(5)
    assert not imager.push(np.zeros((480, 640), np.uint16), K, None)
    assert imager.filled == 0


def test_box_outside_image_reads_as_no_reading():
    box = BodyBox(10.0, 0.0, 2.0, 1.5)  # far off to the right
    assert body_crop(np.full((480, 640), 2000, np.uint16), K, box).max() == 0.0


def test_motion_levels_are_newest_first_means():
    t = 4
    imager = MotionImager(t, size=2)
    assert len(imager.motion_levels(3)) == 0  # nothing held yet
    for i in range(1, 7):  # difference i has value i/10 everywhere; the ring wraps after 4
        imager.push_difference(np.full((2, 2), i / 10, dtype=np.float32))
    np.testing.assert_allclose(imager.motion_levels(3), [0.6, 0.5, 0.4])
    np.testing.assert_allclose(imager.motion_levels(9), [0.6, 0.5, 0.4, 0.3])  # at most t


@pytest.mark.parametrize("box", [
    BodyBox(1e30, 1e30, 0.2, 1e30),  # hip_center at 1e30 m
    BodyBox(0.0, 0.0, 2.0, 3e6),  # x and y scaled by 1e6
    BodyBox(1e6, -1e6, 2.0, 1.5),  # far off the optical axis
    BodyBox(0.0, 0.0, 0.1000001, 1e300),
])
def test_body_crop_of_an_absurd_box_is_empty_not_an_allocation(box):
    """A box that misses the image or spans many images gives the empty crop instead of sizing a huge array."""
    crop = body_crop(np.full((480, 640), 2000, np.uint16), {"fx": 580.0, "fy": 580.0, "cx": 319.5, "cy": 239.5}, box)
    assert crop.shape == (SIZE, SIZE) and not crop.any()


def test_body_crop_with_absurd_intrinsics_is_empty():
    """cx = 1e300 or fx = 1e300: the empty crop, no exception."""
    box = BodyBox(0.0, 0.0, 2.0, 1.5)
    for k in ({"fx": 580.0, "fy": 580.0, "cx": 1e300, "cy": 239.5}, {"fx": 1e300, "fy": 1e300, "cx": 319.5, "cy": 239.5}):
        assert not body_crop(np.full((480, 640), 2000, np.uint16), k, box).any()

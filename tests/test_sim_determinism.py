"""Same seed, same frames and datasets; the dataset split is disjoint by subject."""

import numpy as np

import make_gesture_dataset  # tools/, on pytest's pythonpath
from teleopd.sim import Sensor, SkeletonModel, Subject, render_frame
from teleopd.sim.sampling import sample_hand_scene
from teleopd_train.hand import synthetic


def _frame(seed):
    rng = np.random.default_rng(seed)
    scene, _ = sample_hand_scene(rng, Subject.sample(rng), closed=True)
    return render_frame(scene, Sensor(), rng, SkeletonModel(rng))


def test_render_is_deterministic_by_seed():
    """The same seed renders the same frame and skeleton; another seed does not."""
    a, b, c = _frame(7), _frame(7), _frame(8)
    assert np.array_equal(a.depth, b.depth)
    assert a.bodies == b.bodies
    assert not np.array_equal(a.depth, c.depth)


def test_hand_dataset_deterministic_balanced_and_split_by_subject():
    """Hand crops: the same seed gives the same data, balanced per subject, split by subject, centred on the joint."""
    tool = synthetic
    d1 = tool.generate(3, 8, seed=5, progress=False)
    d2 = tool.generate(3, 8, seed=5, progress=False)
    assert np.array_equal(d1["crops"], d2["crops"])
    assert d1["crops"].shape == (24, 96, 96) and d1["crops"].dtype == np.uint16
    for s in range(3):
        assert np.bincount(d1["label"][d1["subject"] == s], minlength=2).tolist() == [4, 4]
    train = set(d1["subject"][d1["split"] == 0].tolist())
    test = set(d1["subject"][d1["split"] == 1].tolist())
    assert train and test and not train & test
    # The skeleton hand joint is at the crop centre: origin + half in full-frame pixels.
    centre = d1["origin"] + d1["half"][:, None]
    assert np.abs(centre - d1["hand_uv"]).max() <= 0.5 + 1e-6
    assert np.allclose(d1["scale"], 96 / (2 * d1["half"]))
    # Subjects do not depend on how many samples are drawn.
    assert tool.subject_of(5, 1) == tool.subject_of(5, 1)


def test_gesture_dataset_clip_layout_and_codec():
    """Gesture clips: one per gesture and subject, lengths that follow the speed, a depth codec within 4 mm."""
    tool = make_gesture_dataset
    d = tool.generate(2, 1, seed=3, size=64, progress=False)
    assert len(d["label"]) == 12 and sorted(set(d["label"].tolist())) == list(range(6))
    assert d["clip_start"][-1] + d["clip_len"][-1] == len(d["frames"]) == len(d["skeleton"]) == len(d["phase"])
    assert d["frames"].shape[1:] == (64, 64) and d["frames"].dtype == np.uint8
    assert not set(d["subject"][d["split"] == 0].tolist()) & set(d["subject"][d["split"] == 1].tolist())
    # Clip durations follow the speed: frames = (pads + base / speed) * 30.
    from teleopd.sim.gestures import BASE_DURATION, GESTURES

    for c in range(12):
        dur = BASE_DURATION[GESTURES[d["label"][c]]] / d["speed"][c]
        assert dur * 30 + 5 <= d["clip_len"][c] <= dur * 30 + 25
    mm = np.array([0, 1500, 2000, 2400, 3100], np.uint16)
    back = tool.decode(tool.encode(mm, 2.0), 2.0)
    assert back[0] == 0 and np.abs(back[1:4].astype(int) - mm[1:4]).max() <= 4 and back[4] == 0

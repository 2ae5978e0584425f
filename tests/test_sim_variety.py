"""Hand variety: the second (ellipsoid) hand model, geometry families, coverings and held objects."""

import numpy as np
import pytest

from teleopd.sim import HandPose, Sensor
from teleopd.sim.body import Subject, joints_and_prims, Pose
from teleopd.sim.hand import HandDims, HandPlacement, hand_primitives
from teleopd.sim.raycast import render
from teleopd.sim.sampling import sample_hand_scene
from teleopd.sim.variety import FAMILIES, dress_scene, varied_subject

FRONT = HandPlacement(np.array([0.0, 0.05, 1.0]), np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, -1.0]))


def _area(model: str, pose: HandPose) -> int:
    z, _ = render(hand_primitives(HandDims(model=model), pose, FRONT, 5), Sensor())
    return int(np.isfinite(z).sum())


@pytest.mark.parametrize("model", ["capsule", "ellipsoid"])
def test_closing_the_hand_shrinks_its_silhouette(model):
    """Both hand models: a fist facing the sensor covers far fewer pixels than an open hand."""
    open_, fist = _area(model, HandPose.sample(np.random.default_rng(0), "open")), _area(model, HandPose("fist", (1.0,) * 4, (0.0,) * 4, "fist"))
    assert open_ > 1.4 * fist > 0


def test_ellipsoid_model_is_built_of_ellipsoids_only():
    """The second model shares no primitive type with the capsule model's fingers and palm box."""
    p = hand_primitives(HandDims(model="ellipsoid"), HandPose(), FRONT, 5)
    q = hand_primitives(HandDims(), HandPose(), FRONT, 5)
    assert p.ellipsoids and not p.capsules and not p.boxes
    assert q.capsules and q.boxes


def test_the_two_models_draw_different_hands_for_one_pose():
    """Same pose, same size: the silhouettes differ by a good share of their pixels."""
    pose = HandPose.sample(np.random.default_rng(1), "open")
    za, _ = render(hand_primitives(HandDims(), pose, FRONT, 5), Sensor())
    zb, _ = render(hand_primitives(HandDims(model="ellipsoid"), pose, FRONT, 5), Sensor())
    a, b = np.isfinite(za), np.isfinite(zb)
    assert (a ^ b).sum() > 0.15 * a.sum()


def test_unknown_hand_model_is_a_clear_error():
    """A wrong model name lists the known ones."""
    with pytest.raises(ValueError, match="ellipsoid"):
        hand_primitives(HandDims(model="mesh"), HandPose(), FRONT, 5)


def test_families_span_children_to_large_adults():
    """Across subjects every family appears, palms from under 6.8 cm to over 9.5 cm."""
    subs = [varied_subject(np.random.default_rng([9, i]), i) for i in range(200)]
    assert {f for _, f in subs} == set(FAMILIES)
    palms = np.array([s.hand.palm_width for s, _ in subs])
    assert palms.min() < 0.068 and palms.max() > 0.095
    assert any(s.hand.glove_m > 0 for s, _ in subs) and any(s.sleeve_m > 0 for s, _ in subs)
    assert any(s.watch for s, _ in subs)


def test_sleeve_and_watch_add_solids_at_the_wrist():
    """A sleeve cuff and a watch are extra capsules on the forearm."""
    bare = joints_and_prims(Subject(), Pose(), 0, True)[1]
    dressed = joints_and_prims(Subject(sleeve_m=0.03, watch="left"), Pose(), 0, True)[1]
    assert len(dressed.capsules) == len(bare.capsules) + 3  # two sleeves and one watch


def test_some_closed_hands_hold_an_object():
    """dress_scene puts a handle or a box into a share of closed hands, as extra clutter."""
    held = []
    for i in range(30):
        rng = np.random.default_rng([4, i])
        s, _ = varied_subject(rng, i)
        scene, _ = sample_hand_scene(rng, s, True)
        dressed, meta = dress_scene(rng, scene, s, True)
        held.append(meta["held"])
        assert len(dressed.boxes) == len(scene.boxes) + (meta["held"] != "")
    assert 3 <= sum(h in ("handle", "box") for h in held) <= 22

"""Tracker error model: jitter size, hand-joint errors, losses with id changes, left/right swap."""

import numpy as np

from teleopd.sim import JOINT_NAMES, Person, Pose, Scene, Sensor, SkeletonModel, SkeletonParams, Subject
from teleopd.sim.skeleton import SIGMA


def _joints(yaw=0.0):
    return Scene(people=[Person(Subject(), Pose(z=2.5, yaw=yaw))]).people_in_camera(solids=False)[0][0]


def test_jitter_matches_its_sigma_and_is_temporally_correlated():
    J = _joints()
    m = SkeletonModel(np.random.default_rng(0), SkeletonParams(hand_error_rate=0, loss_rate=0))
    true = np.stack([J[n] for n in JOINT_NAMES])
    errs = []
    for _ in range(3000):
        (b,) = m.step([(0, J, 0.0)], Sensor())
        errs.append(np.array([b["joints"][n] for n in JOINT_NAMES]) - true)
    e = np.array(errs)  # (T, 20, 3)
    std = e.std(axis=0).mean(axis=1)
    assert np.all(np.abs(std / SIGMA - 1) < 0.2)
    assert 0.01 <= SIGMA.min() and SIGMA.max() <= 0.03  # 1–3 cm
    lag1 = np.mean([np.corrcoef(e[:-1, j, 0], e[1:, j, 0])[0, 1] for j in range(20)])
    assert abs(lag1 - 0.8) < 0.1


def test_hand_errors_losses_and_new_ids():
    J = _joints()
    rng = np.random.default_rng(1)
    m = SkeletonModel(rng, SkeletonParams(hand_error_rate=0.02, loss_rate=0.01, jitter_scale=0.0))
    ids, off = [], []
    for _ in range(3000):
        bodies = m.step([(0, J, 0.0)], Sensor())
        ids.append(bodies[0]["body_id"] if bodies else -1)
        if bodies:
            off.append(np.linalg.norm(np.array(bodies[0]["joints"]["hand_right"]) - J["hand_right"]))
    ids = np.array(ids)
    assert 0.02 < (ids == -1).mean() < 0.25  # brief losses
    assert len(set(ids[ids >= 0].tolist())) > 3  # new ids after losses
    off = np.array(off)
    err = off[off > 1e-6]
    assert 0.05 < len(err) / len(off) < 0.6 and err.min() >= 0.018 and err.max() <= 0.08 + 1e-9
    # Scripted dropouts report nothing, and the id seen after one is current again.
    assert m.step([(0, J, 0.0)], Sensor(), dropout=True) == []
    assert m.body_id(0) == -1


def test_back_to_the_sensor_swaps_left_and_right():
    J = _joints(yaw=np.pi)
    m = SkeletonModel(np.random.default_rng(0), SkeletonParams(hand_error_rate=0, loss_rate=0, jitter_scale=0.0))
    (b,) = m.step([(0, J, np.pi)], Sensor())
    assert np.allclose(b["joints"]["hand_left"], J["hand_right"])

"""Hand crop generation: a subject whose hand cannot be seen in a pose is redrawn, the others keep their samples."""

import numpy as np

from teleopd.sim.profiles import profile
from teleopd_train.hand import synthetic

# Seed 210, subject 42 (ellipsoid hands, Kinect v1): a child whose closed hand stays inside a wide sleeve.
SEED, HIDDEN = 210, 42


def test_a_subject_hidden_in_every_pose_is_redrawn(monkeypatch):
    monkeypatch.setattr(synthetic, "MAX_TRIES", 40)
    sensor = profile("kinect_v1")
    assert synthetic._subject_samples(SEED, HIDDEN, 0, 2, sensor, 48, True, "ellipsoid") is None
    data = synthetic.generate(HIDDEN + 1, 2, SEED, size=48, sensor=sensor, progress=False, variety=True,
                              renderer="ellipsoid")
    assert len(data["label"]) == 2 * (HIDDEN + 1)
    assert data["subject"][-2:].tolist() == [HIDDEN, HIDDEN] and (data["visible_px"] > 0).all()
    # the subjects before it are the ones a shorter file draws
    first = synthetic.generate(2, 2, SEED, size=48, sensor=sensor, progress=False, variety=True,
                               renderer="ellipsoid")
    assert np.array_equal(first["crops"], data["crops"][:4])

"""Gesture training helpers: mirrored (left-handed) windows."""

import numpy as np
import torch

from teleopd.gesture import model as gm
from teleopd_train.gesture.training import mirrored


def test_mirrored_flips_chosen_rows_and_swaps_pointing_labels():
    """Chosen rows are flipped left-right with point_left/point_right swapped; the others stay as they were."""
    x = torch.rand(4, 1, 5, 7)
    y = torch.tensor([gm.CLASSES.index(c) for c in ("point_left", "point_right", "circle", "point_left")])
    which = np.array([True, True, True, False])
    x0 = x.clone()
    xm, ym = mirrored(x, y, which)
    assert torch.equal(xm[:3], x[:3].flip(-1)) and torch.equal(xm[3], x[3])
    assert [gm.CLASSES[int(k)] for k in ym] == ["point_right", "point_left", "circle", "point_left"]
    assert torch.equal(x, x0)  # the input batch is not changed in place

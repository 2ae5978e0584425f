"""Hand training smoke runs on fresh synthetic crops: cross-subject learning and distillation."""


import numpy as np
import pytest

from teleopd.config import HandConfig
from teleopd.hand import model as hand_model
from teleopd.hand.model import HandNetConfig
from teleopd_train.hand import dataset
from teleopd_train.hand.synthetic import generate
from teleopd_train.hand.train import TrainBudget, accuracy, predict, train_model

SMALL = HandNetConfig(c=1, f=(5,), s=8, u=1, n=(80,))


@pytest.fixture(scope="module")
def crops(tmp_path_factory):
    path = tmp_path_factory.mktemp("hand") / "smoke.npz"
    np.savez(path, **generate(subjects=8, per_subject=60, seed=54321, progress=False))  # 6 train, 2 test people
    d = dataset.load(path, HandConfig(representation="segmented"))
    train, test = (d["split"] == 0) & d["ok"], (d["split"] == 1) & d["ok"]
    return d["image"][train], d["label"][train], d["image"][test], d["label"][test]


def test_a_small_run_learns_people_it_never_saw(crops):
    """A small CNN trained on 6 people classifies 2 others well above chance."""
    x, y, x_test, y_test = crops
    model = train_model(SMALL, x, y, TrainBudget(epochs=6, lr=2e-3), progress=False)
    assert accuracy(predict(model, x_test), y_test) >= 0.65  # measured 0.79 on these 120 crops; chance 0.5


def test_distillation_learns_from_the_teacher_not_the_labels(crops):
    """With every label open, a distilled student follows the shipped teacher; labels alone learn nothing."""
    x, _, x_test, y_test = crops
    teacher = hand_model.load()
    wrong = np.zeros(len(x), np.int64)  # every label "open": only the teacher knows better
    budget = TrainBudget(epochs=6, lr=2e-3, distill_weight=1.0)
    student = predict(train_model(SMALL, x, wrong, budget, progress=False, teacher=teacher), x_test)
    labels_only = predict(train_model(SMALL, x, wrong, TrainBudget(epochs=6, lr=2e-3), progress=False), x_test)
    assert (labels_only >= 0.5).mean() == 0.0
    agreement = ((student >= 0.5) == (predict(teacher, x_test) >= 0.5)).mean()
    assert agreement >= 0.65 and accuracy(student, y_test) >= 0.65  # measured 0.73 and 0.75; labels only: 0.5

"""Hand classifier loading: the architecture check and clear failures; shipped weights load."""

import json

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from teleopd.config import HandConfig
from teleopd.export import export
from teleopd.hand.classifier import DEFAULT_WEIGHTS, HandClassifier, HandModelError, save_weights
from teleopd.hand.crop import crop_settings
from teleopd.hand.model import HandNet, HandNetConfig
from teleopd.onnxnet import RUNTIMES

SMALL = HandNetConfig(c=1, f=(5,), s=8, u=1, n=(80,))
SETTINGS = crop_settings(HandConfig())


def test_round_trip_predicts_the_same(tmp_path):
    torch.manual_seed(0)
    model = HandNet(SMALL).eval()
    save_weights(model, tmp_path / "m.safetensors", "binarized", SETTINGS, {"note": "test"})
    clf = HandClassifier.load(tmp_path / "m.safetensors")
    assert clf.config == SMALL and clf.representation == "binarized" and clf.metadata["note"] == "test"
    img = np.random.default_rng(0).random((50, 50), dtype=np.float32)
    with torch.no_grad():
        want = float(model.probabilities(torch.from_numpy(img)[None, None])[0, 1])
    assert clf.predict(img) == pytest.approx(want, abs=1e-6)
    assert clf.predict_batch(np.stack([img, img])) == pytest.approx([want, want], abs=1e-6)


def test_architecture_mismatch_fails_clearly(tmp_path):
    model = HandNet(SMALL)
    save_weights(model, tmp_path / "m.safetensors", "binarized", SETTINGS,
                 {"architecture": json.dumps(HandNetConfig(c=1, f=(3,), s=8, u=1, n=(80,)).to_dict())})
    with pytest.raises(HandModelError, match="do not fit architecture 1/\\(3\\)/8/1/\\(80\\)"):
        HandClassifier.load(tmp_path / "m.safetensors")


def test_foreign_and_missing_files_fail_clearly(tmp_path):
    save_file({"w": torch.zeros(2)}, str(tmp_path / "plain.safetensors"))
    with pytest.raises(HandModelError, match="format"):
        HandClassifier.load(tmp_path / "plain.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"\x80\x04pickle?")
    with pytest.raises(HandModelError, match="not a safetensors"):
        HandClassifier.load(tmp_path / "junk.safetensors")
    with pytest.raises(HandModelError, match="not found"):
        HandClassifier.load(tmp_path / "none.safetensors")


def test_representation_must_match_the_config(tmp_path):
    save_weights(HandNet(SMALL), tmp_path / "m.safetensors", "segmented", SETTINGS)
    clf = HandClassifier.load(tmp_path / "m.safetensors")
    clf.check(HandConfig(representation="segmented"))
    with pytest.raises(HandModelError, match="segmented"):
        clf.check(HandConfig(representation="binarized"))
    with pytest.raises(HandModelError, match="crop_k = 62"):
        clf.check(HandConfig(representation="segmented", crop_k=80.0))
    with pytest.raises(HandModelError, match="occluder_margin_mm = 200"):
        clf.check(HandConfig(representation="segmented", occluder_margin_mm=0.0))
    with pytest.raises(HandModelError, match="surface_step_mm = 100"):
        clf.check(HandConfig(representation="segmented", surface_step_mm=0.0))


def test_orient_must_match_the_config(tmp_path):
    """A model trained on forearm-oriented crops refuses a config that does not orient them, and back."""
    save_weights(HandNet(SMALL), tmp_path / "f.safetensors", "segmented", SETTINGS, orient="forearm")
    clf = HandClassifier.load(tmp_path / "f.safetensors")
    assert clf.orient == "forearm"
    clf.check(HandConfig(representation="segmented", orient="forearm"))
    with pytest.raises(HandModelError, match="orient = 'forearm'"):
        clf.check(HandConfig(representation="segmented", orient="none"))
    save_weights(HandNet(SMALL), tmp_path / "n.safetensors", "segmented", SETTINGS)
    with pytest.raises(HandModelError, match="orient = 'none'"):
        HandClassifier.load(tmp_path / "n.safetensors").check(HandConfig(representation="segmented", orient="forearm"))


def test_files_without_occluder_settings_mean_the_papers_segmentation(tmp_path):
    save_weights(HandNet(SMALL), tmp_path / "m.safetensors", "segmented", SETTINGS)
    meta = HandClassifier.load(tmp_path / "m.safetensors").metadata
    for key in ("occluder_margin_mm", "surface_step_mm"):
        del meta[key]
    with safe_open(str(tmp_path / "m.safetensors"), framework="pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    save_file(tensors, str(tmp_path / "old.safetensors"), metadata=meta)
    export(tmp_path / "old.safetensors")
    old = HandClassifier.load(tmp_path / "old.safetensors")
    assert old.preprocessing == {**SETTINGS, "occluder_margin_mm": 0.0, "surface_step_mm": 0.0}


# --- the shipped model on fresh synthetic subjects -------------------------------------------------

FLOOR = 0.85  # accuracy floor on ~200 fresh crops (shipped model measured 92.9 %; docs/results/hand.md)


def test_shipped_model_loads_and_matches_its_card():
    clf = HandClassifier.load()
    assert DEFAULT_WEIGHTS.is_file() and clf.path == str(DEFAULT_WEIGHTS)
    card = (DEFAULT_WEIGHTS.parent / "MODEL_CARD.md").read_text()
    assert clf.config.label() in card and clf.representation in card
    clf.check(HandConfig())  # the default config preprocesses as the shipped model expects


def test_a_shipped_file_is_named_by_its_bare_name(tmp_path, monkeypatch):
    """hand.model = "hand_d435_azure.safetensors" is the shipped file, from any working directory; a path is a path."""
    from teleopd.hand.shipped import D435_AZURE_WEIGHTS
    from teleopd.stages.loading import check_hand

    monkeypatch.chdir(tmp_path)
    cfg = HandConfig(model=D435_AZURE_WEIGHTS.name)
    check_hand(cfg)  # the daemon's check before READY finds it too
    clf = HandClassifier.load(cfg.model)
    assert clf.path == str(D435_AZURE_WEIGHTS) and clf.config == HandClassifier.load().config
    clf.check(HandConfig())  # same preprocessing as the default model
    assert D435_AZURE_WEIGHTS.name in (DEFAULT_WEIGHTS.parent / "MODEL_CARD.md").read_text()
    with pytest.raises(HandModelError, match="not found"):
        HandClassifier.load(f"./{D435_AZURE_WEIGHTS.name}")


def test_shipped_model_accuracy_on_fresh_subjects(tmp_path):
    from teleopd_train.hand import dataset
    from teleopd_train.hand.synthetic import generate

    # Seed 12345: subjects never used in training (the shipped model saw dataset seed 0 and scenario seeds).
    data = generate(subjects=5, per_subject=40, seed=12345, progress=False)
    np.savez(tmp_path / "fresh.npz", **data)
    clf = HandClassifier.load()
    d = dataset.load(tmp_path / "fresh.npz", HandConfig(representation=clf.representation, orient=clf.orient))
    p = clf.predict_batch(d["image"][d["ok"]])
    acc = float(((p >= 0.5) == d["label"][d["ok"]]).mean())
    assert acc >= FLOOR, f"shipped model: {acc:.3f} on 200 fresh crops"


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_single_many_and_batch_give_the_torch_models_p_closed(tmp_path, runtime):
    """predict, predict_many and predict_batch on either runtime give the torch model's p_closed (odd map sides:
    floor pooling)."""
    torch.manual_seed(1)
    for k, cfg in enumerate((SMALL, HandNetConfig(c=2, f=(5, 3), s=8, u=2, n=(80, 120)))):
        model = HandNet(cfg).eval()
        save_weights(model, tmp_path / f"m{k}.safetensors", "binarized", SETTINGS)
        clf = HandClassifier.load(tmp_path / f"m{k}.safetensors", runtime=runtime)
        imgs = np.random.default_rng(2).random((8, 50, 50), dtype=np.float32)
        with torch.no_grad():
            want = model.probabilities(torch.from_numpy(imgs)[:, None])[:, 1].numpy()
        assert [clf.predict(im) for im in imgs] == pytest.approx(list(want), abs=1e-6)
        assert clf.predict_many(list(imgs)) == pytest.approx(list(want), abs=1e-6)
        assert list(clf.predict_batch(imgs, batch=3)) == pytest.approx(list(want), abs=1e-6)


def test_shipped_model_carries_its_calibration():
    """The shipped weights hold a fitted temperature and training foreground range; scaling keeps the class."""
    clf = HandClassifier.load()
    assert clf.temperature != 1.0 and 0.25 <= clf.temperature <= 8.0
    lo, hi = clf.fg_range
    assert 0.0 < lo < hi < 1.0
    for p in (0.05, 0.3, 0.7, 0.95):
        q = clf.calibrated(p)
        assert (q >= 0.5) == (p >= 0.5) and abs(q - 0.5) < abs(p - 0.5)  # T > 1 softens, never flips

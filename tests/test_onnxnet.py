"""The shipped ONNX graphs are their safetensors models: same outputs on real inputs, same metadata; stale refused."""

import numpy as np
import onnx
import pytest
import torch

from teleopd.config import GestureConfig, HandConfig
from teleopd.export import export
from teleopd.gesture import model as gm
from teleopd.gesture import network
from teleopd.gesture.motion import MotionImager
from teleopd.hand import model as hand_model
from teleopd.hand.architecture import grid, tensor_shapes
from teleopd.hand.classifier import DEFAULT_WEIGHTS, HandClassifier, HandModelError, save_weights
from teleopd.hand.crop import crop_settings
from teleopd.hand.shipped import D435_AZURE_WEIGHTS
from teleopd.onnxnet import (
    DIGEST_KEY,
    EXPORT_COMMAND,
    RUNTIMES,
    OnnxModelError,
    OnnxNet,
    check_onnx,
    onnx_path,
    read_metadata,
    weights_digest,
)
from teleopd.stages.loading import ModelFileError, read_header

TOLERANCE = 1e-5  # on probabilities: float32 rounding of a different kernel order, nothing more


@pytest.fixture(scope="module")
def crops(tmp_path_factory) -> np.ndarray:
    """Hand crops of two synthetic people, preprocessed as the shipped model expects."""
    from teleopd_train.hand import dataset
    from teleopd_train.hand.synthetic import generate

    path = tmp_path_factory.mktemp("crops") / "crops.npz"
    np.savez(path, **generate(subjects=2, per_subject=40, seed=777, progress=False))
    d = dataset.load(path, HandConfig(representation=HandClassifier.load().representation))
    return d["image"][d["ok"]]


@pytest.fixture(scope="module")
def windows() -> np.ndarray:
    """Motion windows of a simulated person performing two gestures, as the recognizer builds them."""
    from teleopd.sim import Sensor
    from teleopd.sim.streams import plan_stream, render_stream

    plan = plan_stream(31, 9, 2, idle_s=(1.0, 1.5))
    sensor = Sensor()
    imager = MotionImager(GestureConfig().window_frames)
    out = []
    for k, f in enumerate(render_stream(plan, 31, sensor, step=2)):
        imager.push(f.depth, sensor.intrinsics, f.joints)
        if imager.filled == imager.t and k % 3 == 0:
            out.append(imager.image())
    return np.stack(out)


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_shipped_hand_graph_gives_the_safetensors_models_p_closed(crops, runtime):
    """On real crops, the shipped hand ONNX graph's p_closed equals the torch model's of the safetensors file."""
    torch.set_num_threads(1)
    with torch.inference_mode():
        want = hand_model.load().probabilities(torch.from_numpy(crops)[:, None])[:, 1].numpy()
    clf = HandClassifier.load(runtime=runtime)
    got = clf.predict_batch(crops)
    assert len(crops) >= 40 and 0.05 < (want >= 0.5).mean() < 0.95  # both states among the crops
    assert np.abs(got - want).max() <= TOLERANCE
    assert clf.predict_many(list(crops[:5])) == pytest.approx(list(want[:5]), abs=TOLERANCE)


@pytest.mark.parametrize("weights", [network.SHIPPED, network.SHIPPED_TELEOP], ids=["default", "teleop"])
@pytest.mark.parametrize("runtime", RUNTIMES)
def test_shipped_gesture_graph_gives_the_safetensors_models_probabilities(windows, runtime, weights):
    """On real motion windows, each shipped MCCNN ONNX graph's class probabilities equal the torch model's."""
    torch.set_num_threads(1)
    want = gm.predict_proba(gm.load(weights), windows)
    got = np.stack(network.load(weights, runtime=runtime).classify_batch(list(windows)))
    assert len(windows) >= 10 and len(set(want.argmax(1))) >= 2  # more than one class among the windows
    assert np.abs(got - want).max() <= TOLERANCE


@pytest.mark.parametrize("weights", [DEFAULT_WEIGHTS, D435_AZURE_WEIGHTS, network.SHIPPED, network.SHIPPED_TELEOP],
                         ids=["hand", "hand-d435-azure", "gesture", "gesture-teleop"])
def test_shipped_graph_carries_its_weights_metadata_and_digest(weights):
    """Each shipped graph's metadata is its safetensors file's (temperature, ranges, architecture, metrics)
    plus that file's SHA-256, read the same by onnx and by the runtime's own reader."""
    meta, _ = read_header(weights)
    props = {p.key: p.value for p in onnx.load(str(onnx_path(weights))).metadata_props}
    assert props == {**meta, DIGEST_KEY: weights_digest(weights)}
    assert read_metadata(onnx_path(weights)) == props
    assert "temperature" in meta and check_onnx(weights) == onnx_path(weights)


def test_runtime_models_carry_the_safetensors_calibration():
    """The runtime classifiers take temperature, foreground range and classes from the safetensors metadata."""
    torch_gesture = gm.load()
    g = network.load()
    assert g.temperature == torch_gesture.temperature != 1.0 and g.classes == torch_gesture.classes
    h = HandClassifier.load()
    meta, _ = read_header(DEFAULT_WEIGHTS)
    assert h.temperature == float(meta["temperature"]) and list(h.fg_range) == pytest.approx(eval(meta["fg_range"]))


def test_a_missing_graph_names_the_file_and_the_command(tmp_path):
    """Weights without their ONNX graph are refused with the graph's path and the command that regenerates it."""
    path = tmp_path / "m.safetensors"
    save_weights(hand_model.HandNet(grid()[0]), path, "binarized", crop_settings(HandConfig()))
    onnx_path(path).unlink()
    with pytest.raises(HandModelError, match=f"{onnx_path(path)}: ONNX graph .* not found.*{EXPORT_COMMAND} {path}"):
        HandClassifier.load(path)
    export(path)
    HandClassifier.load(path)


def test_a_graph_of_other_weights_is_refused_as_stale(tmp_path):
    """Retrained weights beside the graph of the old ones: refused by the start-up check and by the loaders."""
    path = tmp_path / "g.safetensors"
    gm.save(gm.MCCNN(hidden=16), path)
    old = onnx_path(path).read_bytes()
    gm.save(gm.MCCNN(hidden=16), path)  # new weights, new graph ...
    onnx_path(path).write_bytes(old)  # ... and the old graph put back
    with pytest.raises(OnnxModelError, match=f"exported from other weights.*{EXPORT_COMMAND} {path}"):
        OnnxNet(path)
    with pytest.raises(network.ArchitectureError, match="stale"):
        network.load(path)
    from teleopd.stages.loading import check_gesture

    with pytest.raises(ModelFileError, match=f"gesture.model: {onnx_path(path)}"):
        check_gesture(GestureConfig(model=str(path)))


def test_every_table1_architecture_has_the_torch_models_tensor_shapes():
    """The torch-free shape check knows every HandNetConfig of the §3.3 grid exactly as HandNet builds it."""
    for cfg in grid():
        assert tensor_shapes(cfg) == {k: tuple(v.shape) for k, v in hand_model.HandNet(cfg).state_dict().items()}


@pytest.mark.parametrize("runtime", RUNTIMES)
def test_table1_family_exports_and_runs(tmp_path, runtime):
    """The grid's extremes (1 or 2 conv layers, 3 or 5 kernels, 1 or 2 dense layers) export and match torch."""
    torch.manual_seed(3)
    imgs = np.random.default_rng(3).random((4, 50, 50), dtype=np.float32)
    picks = [c for c in grid() if c.s in (8, 32) and c.n[0] == 160 and c.f[0] == (3 if c.c == 1 else 5)]
    assert {(c.c, c.u) for c in picks} == {(1, 1), (1, 2), (2, 1), (2, 2)}
    for k, cfg in enumerate(picks):
        model = hand_model.HandNet(cfg).eval()
        path = tmp_path / f"m{k}.safetensors"
        save_weights(model, path, "segmented", crop_settings(HandConfig()))
        with torch.no_grad():
            want = model.probabilities(torch.from_numpy(imgs)[:, None])[:, 1].numpy()
        got = HandClassifier.load(path, runtime=runtime).predict_batch(imgs)
        assert np.abs(got - want).max() <= TOLERANCE, cfg.label()


def test_gesture_architecture_variants_export_and_run(tmp_path):
    """An MCCNN with another hidden width and pooling exports and gives the torch model's probabilities."""
    torch.manual_seed(4)
    model = gm.MCCNN(hidden=64, pool=4).eval()
    path = tmp_path / "g.safetensors"
    gm.save(model, path)
    x = (np.random.default_rng(4).random((3, 100, 100)) * 255).astype(np.uint8)
    for runtime in RUNTIMES:
        got = np.stack(network.load(path, runtime).classify_batch(list(x)))
        assert np.abs(got - gm.predict_proba(model, x)).max() <= TOLERANCE


def test_unknown_runtime_is_refused():
    """A runtime name that is not onnxruntime or opencv is an error naming the known ones."""
    with pytest.raises(ValueError, match="onnxruntime"):
        OnnxNet(DEFAULT_WEIGHTS, "tensorrt")

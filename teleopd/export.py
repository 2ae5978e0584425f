"""ONNX export of the shipped CNNs from their safetensors weights (torch and onnx: training side, never the daemon)."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

from teleopd.onnxnet import DIGEST_KEY, onnx_path, weights_digest
from teleopd.stages.loading import read_header

__all__ = ["OPSET", "export", "export_module"]

OPSET = 17  # Conv, MaxPool, Gemm, Pad(edge), Tanh, Relu: all in opset 17 for onnxruntime and OpenCV 4.8+


def export_module(module, example, weights: str | Path, names: tuple[str, str]) -> Path:
    """Write `module` (a torch nn.Module in eval mode) as the ONNX graph of `weights`, batch axis dynamic;
    the graph's metadata repeats the weights' metadata and records their SHA-256."""
    import onnx
    import torch

    buf = io.BytesIO()
    with torch.inference_mode(), warnings.catch_warnings():
        # The TorchScript exporter needs no onnxscript and writes a plain static graph; it warns that it is
        # deprecated and that the replicate padding's strided slices are not constant-folded.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", UserWarning)
        torch.onnx.export(module, (example,), buf, dynamo=False, opset_version=OPSET, input_names=[names[0]],
                          output_names=[names[1]], dynamic_axes={names[0]: {0: "batch"}, names[1]: {0: "batch"}})
    graph = onnx.load_from_string(buf.getvalue())
    meta, _ = read_header(Path(weights))
    meta[DIGEST_KEY] = weights_digest(weights)
    onnx.helper.set_model_props(graph, meta)
    onnx.checker.check_model(graph)
    out = onnx_path(weights)
    onnx.save(graph, str(out))
    out.chmod(0o644)  # shipped with the package: readable by the service user
    return out


def export(weights: str | Path) -> Path:
    """Regenerate the ONNX graph of a hand or gesture weights file (which one: from its metadata)."""
    from teleopd.gesture import model as gesture_model
    from teleopd.hand import classifier
    from teleopd.hand import model as hand_model

    meta, _ = read_header(Path(weights))
    if meta.get("format") == classifier.FORMAT:
        return hand_model.export_onnx(hand_model.load(weights), weights)
    if meta.get("architecture") == gesture_model.ARCH_NAME:
        return gesture_model.export_onnx(gesture_model.load(weights), weights)
    raise ValueError(f"{weights}: neither a hand ({classifier.FORMAT}) nor a gesture ({gesture_model.ARCH_NAME}) "
                     "weights file")

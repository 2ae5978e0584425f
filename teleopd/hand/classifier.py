"""Shipped hand-state classifier: the safetensors file's checked header and metadata, its ONNX graph for inference."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from teleopd.config import HandConfig
from teleopd.hand.architecture import HandNetConfig, tensor_shapes
from teleopd.hand.crop import SIDE, HandCrop, crop_hand
from teleopd.hand.settings import ORIENTS, PREPROCESSING, mismatch, trained_settings
from teleopd.hand.shipped import DEFAULT_WEIGHTS, weights_path
from teleopd.onnxnet import OnnxModelError, OnnxNet
from teleopd.stages.loading import ModelFileError, read_header

__all__ = ["CLASSES", "DEFAULT_WEIGHTS", "FORMAT", "HandClassifier", "HandModelError", "classify_hand",
           "read_weights", "save_weights"]

FORMAT = "teleopd.hand/1"
CLASSES = ("open", "closed")  # softmax index 1 is p_closed


class HandModelError(ValueError):
    """Weights that are missing, not ours, or do not fit the architecture they claim."""


def save_weights(model, path: str | Path, representation: str, preprocessing: Mapping[str, float],
                 extra: Mapping[str, Any] | None = None, orient: str = "none") -> None:
    """Write a HandNet as .safetensors (architecture and preprocessing in the metadata) and its ONNX graph."""
    from safetensors.torch import save_file

    from teleopd.hand.model import export_onnx

    if representation not in ("binarized", "segmented"):
        raise ValueError(f"representation {representation!r}")
    if orient not in ORIENTS:
        raise ValueError(f"orient {orient!r}")
    meta = {
        "format": FORMAT,
        "architecture": json.dumps(model.config.to_dict()),
        "classes": json.dumps(list(CLASSES)),
        "representation": representation,
        "orient": orient,
        **{k: repr(float(preprocessing[k])) for k in PREPROCESSING},
        "saved": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    meta.update({k: v if isinstance(v, str) else json.dumps(v) for k, v in (extra or {}).items()})
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    save_file(tensors, str(path), metadata=meta)
    export_onnx(model, path)


def read_weights(path: Path) -> tuple[HandNetConfig, dict[str, str]]:
    """(architecture, metadata) of a hand weights file, its header checked; HandModelError on any mismatch."""
    if not path.is_file():
        raise HandModelError(f"{path}: hand model weights not found")
    try:
        meta, shapes = read_header(path)
    except ModelFileError as e:
        raise HandModelError(str(e)) from None
    if meta.get("format") != FORMAT:
        raise HandModelError(f"{path}: metadata format is {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        config = HandNetConfig.from_dict(json.loads(meta["architecture"]))
        meta["representation"]
    except (KeyError, ValueError, TypeError) as e:
        raise HandModelError(f"{path}: bad or missing architecture metadata ({e})") from None
    if meta.get("orient", "none") not in ORIENTS:
        raise HandModelError(f"{path}: orient {meta.get('orient')!r} is not one of {list(ORIENTS)}")
    if json.loads(meta.get("classes", "[]")) != list(CLASSES):
        raise HandModelError(f"{path}: classes {meta.get('classes')} are not {list(CLASSES)}")
    expected = tensor_shapes(config)
    found = {k: tuple(v) for k, v in shapes.items()}
    if expected != found:
        missing = sorted(set(expected) - set(found))
        extra = sorted(set(found) - set(expected))
        wrong = [f"{k} {found[k]} != {expected[k]}" for k in sorted(set(expected) & set(found))
                 if found[k] != expected[k]]
        raise HandModelError(
            f"{path}: tensors do not fit architecture {config.label()} "
            f"(missing {missing[:3]}, unexpected {extra[:3]}, wrong shape {wrong[:3]})")
    return config, meta


class HandClassifier:
    """A hand model's ONNX graph plus the preprocessing it was trained with; predict() gives p_closed."""

    def __init__(self, net: OnnxNet, config: HandNetConfig, representation: str,
                 preprocessing: Mapping[str, float], metadata: Mapping[str, str] | None = None,
                 path: str = "") -> None:
        self.net = net
        self.config = config
        self.representation = representation
        self.preprocessing = {k: float(preprocessing[k]) for k in PREPROCESSING}
        self.metadata = dict(metadata or {})
        self.path = path
        self.orient = self.metadata.get("orient", "none")  # files from before hand.orient: unrotated crops
        # Temperature scaling (Guo et al. 2017) fitted after training; 1 = the raw softmax.
        self.temperature = float(self.metadata.get("temperature", "1.0"))
        # Foreground share of the training crops (0.5 and 99.5 percentiles); [0, 1] = no check.
        self.fg_range = tuple(float(v) for v in json.loads(self.metadata.get("fg_range", "[0.0, 1.0]")))

    @classmethod
    def load(cls, path: str | Path | None = None, runtime: str = "") -> "HandClassifier":
        """Load a model ("" / None: the shipped one) on `runtime` (teleopd.onnxnet); HandModelError on any mismatch."""
        path = weights_path(path)
        config, meta = read_weights(path)
        preprocessing = trained_settings(meta)
        try:
            net = OnnxNet(path, runtime)
        except OnnxModelError as e:
            raise HandModelError(str(e)) from None
        return cls(net, config, meta["representation"], preprocessing, meta, str(path))

    def check(self, cfg: HandConfig) -> None:
        """Raise HandModelError when the stage config preprocesses differently from training."""
        problem = mismatch(self.representation, self.orient, self.preprocessing, cfg)
        if problem is not None:
            raise HandModelError(f"{self.path}: {problem}")

    def predict(self, image: np.ndarray) -> float:
        """p_closed of one (50, 50) float32 crop."""
        return self.predict_many([image])[0]

    def predict_many(self, images: list[np.ndarray]) -> list[float]:
        """p_closed of several (50, 50) crops in one pass of the network (teleopd.batching)."""
        x = np.stack([np.asarray(i, dtype=np.float32) for i in images]).reshape(-1, 1, SIDE, SIDE)
        return [_p_closed(logits) for logits in self.net(x).tolist()]

    def calibrated(self, p_closed: float) -> float:
        """Temperature-scaled p_closed: sigmoid(logit(p) / T)."""
        p = min(max(p_closed, 1e-7), 1.0 - 1e-7)
        return 1.0 / (1.0 + math.exp(-math.log(p / (1.0 - p)) / self.temperature))

    def in_distribution(self, image: np.ndarray) -> bool:
        """Whether the crop's foreground share lies within that of the training crops."""
        fg = float(np.count_nonzero(image)) / image.size
        return self.fg_range[0] <= fg <= self.fg_range[1]

    def predict_batch(self, images: np.ndarray, batch: int = 512) -> np.ndarray:
        """p_closed of (B, 50, 50) crops."""
        x = np.ascontiguousarray(images, dtype=np.float32).reshape(-1, 1, SIDE, SIDE)
        out = [_softmax(self.net(x[i: i + batch]))[:, 1] for i in range(0, len(x), batch)]
        return np.concatenate(out).astype(np.float32) if out else np.zeros(0, np.float32)


def _p_closed(logits: list[float]) -> float:
    """softmax(logits)[1], stable: exp(l1 - m) / sum exp(l - m)."""
    m = max(logits)
    e = [math.exp(v - m) for v in logits]
    return e[1] / sum(e)


def _softmax(logits: np.ndarray) -> np.ndarray:
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def classify_hand(
    classifier: HandClassifier,
    depth: np.ndarray,
    intrinsics: Mapping[str, float],
    joint: Sequence[float] | None,
    cfg: HandConfig = HandConfig(),
    elbow: Sequence[float] | None = None,
) -> tuple[HandCrop, float | None]:
    """Crop + CNN for one frame: (crop, p_closed), p_closed None when the state is unknown."""
    crop = crop_hand(depth, intrinsics, joint, cfg, elbow)
    return crop, (classifier.predict(crop.image) if crop.ok else None)

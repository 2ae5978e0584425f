"""Shipped hand-state classifier: safe safetensors loading with an architecture check, lean inference."""

from __future__ import annotations

import copy
import json
import math
import time
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from teleopd.config import HandConfig
from teleopd.hand.crop import ORIENTS, PREPROCESSING, SIDE, HandCrop, crop_hand, crop_settings
from teleopd.hand.model import HandNet, HandNetConfig

FORMAT = "teleopd.hand/1"
CLASSES = ("open", "closed")  # softmax index 1 is p_closed
DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "hand_default.safetensors"


class HandModelError(ValueError):
    """Weights that are missing, not ours, or do not fit the architecture they claim."""


def save_weights(model: HandNet, path: str | Path, representation: str, preprocessing: Mapping[str, float],
                 extra: Mapping[str, Any] | None = None, orient: str = "none") -> None:
    """Write a model as .safetensors; the architecture and preprocessing go in the metadata."""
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


class HandClassifier:
    """A loaded HandNet plus the preprocessing it was trained with; predict() gives p_closed."""

    def __init__(self, model: HandNet, representation: str, preprocessing: Mapping[str, float],
                 metadata: Mapping[str, str] | None = None, path: str = "") -> None:
        self.model = model.eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self._single = _fast_single_image(self.model)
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
    def load(cls, path: str | Path | None = None, threads: int | None = 1) -> "HandClassifier":
        """Load weights ("" / None: the shipped model); raise HandModelError on any mismatch."""
        path = Path(path) if path else DEFAULT_WEIGHTS
        if threads:
            torch.set_num_threads(threads)  # one small image per frame: threads only add overhead
        if not path.is_file():
            raise HandModelError(f"{path}: hand model weights not found")
        try:
            with safe_open(str(path), framework="pt") as f:
                meta = f.metadata() or {}
                tensors = {k: f.get_tensor(k) for k in f.keys()}
        except Exception as e:  # safetensors raises its own error types for non-safetensors files
            raise HandModelError(f"{path}: not a safetensors file ({e})") from None
        if meta.get("format") != FORMAT:
            raise HandModelError(f"{path}: metadata format is {meta.get('format')!r}, expected {FORMAT!r}")
        try:
            config = HandNetConfig.from_dict(json.loads(meta["architecture"]))
            representation = meta["representation"]
            # files from before the occluder measures were trained on the paper's D_min (0 = off)
            preprocessing = {k: float(meta[k] if k in ("crop_k", "threshold_mm") else meta.get(k, "0"))
                             for k in PREPROCESSING}
        except (KeyError, ValueError, TypeError) as e:
            raise HandModelError(f"{path}: bad or missing architecture metadata ({e})") from None
        if meta.get("orient", "none") not in ORIENTS:
            raise HandModelError(f"{path}: orient {meta.get('orient')!r} is not one of {list(ORIENTS)}")
        if json.loads(meta.get("classes", "[]")) != list(CLASSES):
            raise HandModelError(f"{path}: classes {meta.get('classes')} are not {list(CLASSES)}")
        model = HandNet(config)
        expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
        found = {k: tuple(v.shape) for k, v in tensors.items()}
        if expected != found:
            missing = sorted(set(expected) - set(found))
            extra = sorted(set(found) - set(expected))
            wrong = [f"{k} {found[k]} != {expected[k]}" for k in sorted(set(expected) & set(found))
                     if found[k] != expected[k]]
            raise HandModelError(
                f"{path}: tensors do not fit architecture {config.label()} "
                f"(missing {missing[:3]}, unexpected {extra[:3]}, wrong shape {wrong[:3]})")
        model.load_state_dict(tensors, strict=True)
        return cls(model, representation, preprocessing, meta, str(path))

    @property
    def config(self) -> HandNetConfig:
        """The architecture."""
        return self.model.config

    def check(self, cfg: HandConfig) -> None:
        """Raise HandModelError when the stage config preprocesses differently from training."""
        if cfg.representation != self.representation:
            raise HandModelError(f"{self.path}: model was trained on {self.representation} crops, "
                                 f"hand.representation is {cfg.representation!r}")
        if cfg.orient != self.orient:
            raise HandModelError(f"{self.path}: model was trained on crops with orient = {self.orient!r}, "
                                 f"hand.orient is {cfg.orient!r}")
        # K, T and the occluder measures change what a crop looks like: a silent mismatch would
        # only show as a worse accuracy, so it is an error too.
        for key, configured in crop_settings(cfg).items():
            if abs(self.preprocessing[key] - configured) > 1e-6:
                raise HandModelError(f"{self.path}: model was trained with {key} = {self.preprocessing[key]:g}, "
                                     f"hand.{key} is {configured:g} (retrain, or point hand.model elsewhere)")

    @torch.inference_mode()
    def predict(self, image: np.ndarray) -> float:
        """p_closed of one (50, 50) float32 crop."""
        x = torch.from_numpy(np.ascontiguousarray(image, dtype=np.float32)).view(1, 1, SIDE, SIDE)
        logits = self._single(x)[0].tolist()
        # softmax(logits)[1], stable: exp(l1 - m) / sum exp(l - m)
        m = max(logits)
        e = [math.exp(v - m) for v in logits]
        return e[1] / sum(e)

    @torch.inference_mode()
    def predict_many(self, images: list[np.ndarray]) -> list[float]:
        """p_closed of several (50, 50) crops in one pass of the single-image network (teleopd.batching);
        one crop gives exactly predict()."""
        if len(images) == 1:
            return [self.predict(images[0])]
        x = torch.from_numpy(np.stack([np.asarray(i, dtype=np.float32) for i in images])).view(-1, 1, SIDE, SIDE)
        out = []
        for logits in self._single(x).tolist():
            m = max(logits)
            e = [math.exp(v - m) for v in logits]
            out.append(e[1] / sum(e))
        return out

    def calibrated(self, p_closed: float) -> float:
        """Temperature-scaled p_closed: sigmoid(logit(p) / T)."""
        p = min(max(p_closed, 1e-7), 1.0 - 1e-7)
        return 1.0 / (1.0 + math.exp(-math.log(p / (1.0 - p)) / self.temperature))

    def in_distribution(self, image: np.ndarray) -> bool:
        """Whether the crop's foreground share lies within that of the training crops."""
        fg = float(np.count_nonzero(image)) / image.size
        return self.fg_range[0] <= fg <= self.fg_range[1]

    @torch.inference_mode()
    def predict_batch(self, images: np.ndarray, batch: int = 512) -> np.ndarray:
        """p_closed of (B, 50, 50) crops."""
        x = torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32)).reshape(-1, 1, SIDE, SIDE)
        out = [torch.softmax(self.model(x[i: i + batch]), 1)[:, 1] for i in range(0, len(x), batch)]
        return torch.cat(out).numpy() if out else np.zeros(0, np.float32)


class _MaxPool2x2(torch.nn.Module):
    """MaxPool2d(2) (floor mode) as two strided maxima: ~10× faster than the ATen kernel on one small image."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[2] // 2 * 2, x.shape[3] // 2 * 2
        x = x[:, :, :h, :w]
        x = torch.maximum(x[:, :, 0::2], x[:, :, 1::2])
        return torch.maximum(x[..., 0::2], x[..., 1::2])


def _fast_single_image(model: HandNet) -> torch.nn.Module:
    """The same network for batch 1: strided pooling, traced and frozen (~0.35 ms instead of ~0.55 ms)."""
    fast = copy.deepcopy(model).eval()
    for i, layer in enumerate(fast.layers):
        if isinstance(layer, torch.nn.MaxPool2d):
            fast.layers[i] = _MaxPool2x2()
    try:
        with torch.inference_mode(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript still works in torch 2.13
            # check_trace off: its re-run comparison imports torch.testing, ~3 s of start-up; the tests
            # compare this network with the eager one instead.
            return torch.jit.freeze(torch.jit.trace(fast, torch.zeros(1, 1, SIDE, SIDE), check_trace=False))
    except Exception:  # pragma: no cover - TorchScript unavailable: the eager copy is still exact
        return fast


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

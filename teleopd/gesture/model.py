"""Multi-channel CNN of paper 2 (§II-B, Table I): motion image, Sobel-x, Sobel-y, one CNN each."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from teleopd.gesture import network
from teleopd.gesture.motion import SIZE
from teleopd.gesture.network import ARCH_NAME, ARCH_VERSION, CLASSES, SHIPPED, ArchitectureError

__all__ = ["ARCH_NAME", "ARCH_VERSION", "CLASSES", "MCCNN", "SHIPPED", "ArchitectureError", "StridedMaxPool", "card",
           "export_onnx", "load", "predict_proba", "save", "to_input"]

# Sobel kernels of eq. 2, fixed (not learned): they encode the prior on motion-shape edges.
SOBEL_X = ((-1.0, 0.0, 1.0), (-2.0, 0.0, 2.0), (-1.0, 0.0, 1.0))
SOBEL_Y = ((1.0, 2.0, 1.0), (0.0, 0.0, 0.0), (-1.0, -2.0, -1.0))


class StridedMaxPool(nn.Module):
    """MaxPool2d(k) (stride k, floor mode) as 2·k strided maxima: same values, ~5× faster than the
    ATen kernel on one small image (batch-1 recognition is the daemon's case)."""

    def __init__(self, k: int):
        super().__init__()
        self.k = k

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k = self.k
        h, w = (x.shape[-2] // k) * k, (x.shape[-1] // k) * k
        rows = x[..., 0:h:k, :]
        for i in range(1, k):
            rows = torch.maximum(rows, x[..., i:h:k, :])
        out = rows[..., 0:w:k]
        for j in range(1, k):
            out = torch.maximum(out, rows[..., j:w:k])
        return out


def _channel(depth: int, filters: tuple[int, int], kernels: tuple[int, int], pool: int) -> nn.Sequential:
    # Paper 2's cubic kernel is 5×5×R over a stack of R motion images. A 3-D kernel whose depth
    # equals the stack depth, without padding in z, is exactly a 2-D convolution with R input
    # channels; with the default single motion image per channel (R = 1) it reduces to 5×5.
    return nn.Sequential(
        nn.Conv2d(depth, filters[0], kernels[0]),  # 100 → 96
        StridedMaxPool(pool),  # 96 → 19
        nn.Tanh(),
        nn.Conv2d(filters[0], filters[1], kernels[1]),  # 19 → 16
        StridedMaxPool(pool),  # 16 → 3
        nn.Tanh(),
    )


class MCCNN(nn.Module):
    """Three-channel CNN (image, Sobel-x, Sobel-y) → hidden tanh layer → logistic regression."""

    def __init__(
        self,
        classes: tuple[str, ...] = CLASSES,
        depth: int = 1,
        filters: tuple[int, int] = (20, 50),
        kernels: tuple[int, int] = (5, 4),
        pool: int = 5,
        hidden: int = 500,
        size: int = SIZE,
    ):
        super().__init__()
        self.classes = tuple(classes)
        self.depth = depth
        self.filters = tuple(filters)
        self.kernels = tuple(kernels)
        self.pool = pool
        self.hidden_units = hidden
        self.size = size
        sobel = torch.tensor([SOBEL_X, SOBEL_Y], dtype=torch.float32).unsqueeze(1)  # (2, 1, 3, 3)
        self.register_buffer("sobel", sobel, persistent=False)
        self.channels = nn.ModuleList(_channel(depth, self.filters, self.kernels, pool) for _ in range(3))
        self.side = self.feature_side(size, kernels, pool)
        self.hidden = nn.Linear(3 * self.filters[1] * self.side**2, hidden)
        self.output = nn.Linear(hidden, len(self.classes))
        # Calibration: softmax(logits / temperature) are calibrated probabilities (fitted after training
        # on windows of people it was not trained on; 1.0 = uncalibrated). Not part of the architecture.
        self.temperature = 1.0

    @staticmethod
    def feature_side(size: int, kernels: tuple[int, int], pool: int) -> int:
        """Side of each final feature map (100 → 96 → 19 → 16 → 3 with Table I)."""
        return network.feature_side(size, kernels, pool)

    def channel_inputs(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The three channel inputs: the motion image(s) and their Sobel-x and Sobel-y (same size)."""
        b, r, h, w = x.shape
        # Replicate padding so the Sobel channels stay size×size and a crop border is not an edge;
        # ÷4 brings the Sobel response (|·| ≤ 4) to the image's range for the tanh units.
        edges = F.conv2d(F.pad(x.reshape(b * r, 1, h, w), (1, 1, 1, 1), mode="replicate"), self.sobel) / 4.0
        edges = edges.reshape(b, r, 2, h, w)
        return [x, edges[:, :, 0], edges[:, :, 1]]

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Concatenated 3×3 feature maps of the three channels (Fig. 2), flattened."""
        return torch.cat([c(xi).flatten(1) for c, xi in zip(self.channels, self.channel_inputs(x), strict=True)], 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, classes) for motion images x (B, depth, size, size) scaled to [0, 1]."""
        return self.output(torch.tanh(self.hidden(self.features(x))))

    def architecture(self) -> dict[str, str]:
        """What a weights file must say to be loaded into this model."""
        return {
            "architecture": ARCH_NAME,
            "version": ARCH_VERSION,
            "classes": ",".join(self.classes),
            "depth": str(self.depth),
            "filters": ",".join(map(str, self.filters)),
            "kernels": ",".join(map(str, self.kernels)),
            "pool": str(self.pool),
            "hidden": str(self.hidden_units),
            "size": str(self.size),
        }

    def classify_batch(self, images: list[np.ndarray]) -> list[np.ndarray]:
        """Class probabilities of several uint8 motion windows (the runtime GestureNet's API, for tools)."""
        return list(predict_proba(self, np.stack(images)))


def to_input(images: np.ndarray) -> torch.Tensor:
    """uint8 motion images (B, H, W) or (B, R, H, W) → float tensor (B, R, H, W) in [0, 1]."""
    a = np.asarray(images)
    if a.ndim == 3:
        a = a[:, None]
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32) / np.float32(255.0))


@torch.inference_mode()
def predict_proba(model: MCCNN, images: np.ndarray) -> np.ndarray:
    """Class probabilities (B, classes) for uint8 motion images."""
    model.eval()
    return torch.softmax(model(to_input(images)), dim=1).numpy()


def save(model: MCCNN, path: str | Path, card: dict[str, Any] | None = None) -> None:
    """Write weights + architecture (+ optional training facts) as .safetensors."""
    from safetensors.torch import save_file

    meta = model.architecture()
    meta["temperature"] = repr(float(model.temperature))
    if card:
        meta["card"] = json.dumps(card, sort_keys=True)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(path), metadata=meta)
    Path(path).chmod(0o644)  # shipped with the package: readable by the service user
    export_onnx(model, path)


def export_onnx(model: MCCNN, weights: str | Path) -> Path:
    """Write the ONNX graph of `weights` (input "window" (B, depth, size, size) in [0, 1] -> "logits")."""
    import copy

    from teleopd.export import export_module

    plain = copy.deepcopy(model).eval()
    for channel in plain.channels:  # the same values; MaxPool is one graph node for every runtime
        for i, layer in enumerate(channel):
            if isinstance(layer, StridedMaxPool):
                channel[i] = nn.MaxPool2d(layer.k)
    example = torch.zeros(1, model.depth, model.size, model.size)
    return export_module(plain, example, weights, ("window", "logits"))


def load(path: str | Path = "") -> MCCNN:
    """The torch model of a weights file ("" = the shipped one), refusing a file of another architecture."""
    from safetensors import safe_open

    path = Path(path) if path else SHIPPED
    if not path.is_file():
        raise FileNotFoundError(f"gesture model {path}: no such file")
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    model = MCCNN(**network.architecture(meta, path))
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if shapes != got:
        diff = sorted(set(shapes.items()) ^ set(got.items()))
        raise ArchitectureError(f"{path}: tensors do not match the declared architecture: {diff[:4]}")
    model.load_state_dict(tensors)
    model.temperature = network.temperature(meta, path)
    model.eval()
    return model


def card(path: str | Path = "") -> dict[str, Any]:
    """Training facts stored with a weights file (empty when none)."""
    from safetensors import safe_open

    with safe_open(str(Path(path) if path else SHIPPED), framework="pt") as f:
        text = (f.metadata() or {}).get("card", "")
    return json.loads(text) if text else {}

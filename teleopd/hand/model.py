"""HandNet: the parameterized CNN family of paper 1 §3.3 (C conv layers, U dense layers)."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from teleopd.hand.architecture import INPUT_SIZE, HandNetConfig, feature_side, grid

__all__ = ["INPUT_SIZE", "HandNet", "HandNetConfig", "count_weights", "export_onnx", "feature_side", "grid", "load"]


class HandNet(nn.Module):
    """Valid convs + 2×2 max-pool, ReLU, dense layers, a linear class layer; forward returns logits."""

    def __init__(self, config: HandNetConfig = HandNetConfig()) -> None:
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        channels = 1
        for k in config.f:
            layers += [nn.Conv2d(channels, config.s, k), nn.ReLU(), nn.MaxPool2d(2)]
            channels = config.s
        layers.append(nn.Flatten())
        width = config.s * feature_side(config.f) ** 2
        for units in config.n:
            layers += [nn.Linear(width, units), nn.ReLU()]
            width = units
        layers.append(nn.Linear(width, config.n_classes))
        self.layers = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, n_classes) of a (B, 1, 50, 50) batch; softmax is applied at inference."""
        return self.layers(x)

    def probabilities(self, x: torch.Tensor) -> torch.Tensor:
        """Softmax class distribution, the paper's output layer."""
        return torch.softmax(self.forward(x), dim=-1)


def count_weights(model: nn.Module) -> int:
    """Trainable parameters (weights and biases), Table 1's "weights" column."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def load(path: str | Path | None = None) -> HandNet:
    """The torch model of a hand weights file ("" / None: the shipped one), checked as the classifier checks it."""
    from safetensors import safe_open

    from teleopd.hand.classifier import read_weights
    from teleopd.hand.shipped import weights_path

    path = weights_path(path)
    config, _ = read_weights(path)
    with safe_open(str(path), framework="pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    model = HandNet(config)
    model.load_state_dict(tensors, strict=True)
    return model.eval()


def export_onnx(model: HandNet, weights: str | Path) -> Path:
    """Write the ONNX graph of `weights` (input "crop" (B, 1, 50, 50) -> "logits" (B, classes))."""
    from teleopd.export import export_module

    return export_module(model.eval(), torch.zeros(1, 1, INPUT_SIZE, INPUT_SIZE), weights, ("crop", "logits"))


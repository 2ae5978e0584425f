"""HandNet's architecture, torch-free: the §3.3 grid point (C conv layers, U dense layers) and its tensor shapes."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["INPUT_SIZE", "HandNetConfig", "feature_side", "grid", "tensor_shapes"]

INPUT_SIZE = 50  # paper 1: every network sees a single-channel 50×50 image


@dataclass(frozen=True)
class HandNetConfig:
    """One point of the §3.3 grid: C, F, S, U, N (+ class count)."""

    c: int = 2  # convolutional layers, 1 or 2
    f: tuple[int, ...] = (3, 5)  # kernel size per conv layer, each 3 or 5
    s: int = 32  # filters per conv layer: 8, 16 or 32
    u: int = 2  # hidden dense layers, 1 or 2
    n: tuple[int, ...] = (160, 160)  # units per hidden dense layer, each 80, 120 or 160
    n_classes: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "f", tuple(int(k) for k in self.f))
        # Table 1 writes U=1 rows as "(160, 0)": drop the zero-width placeholder.
        object.__setattr__(self, "n", tuple(int(k) for k in self.n if int(k) != 0))
        if self.c < 1 or len(self.f) != self.c:
            raise ValueError(f"HandNetConfig: need len(f) == c >= 1, got c={self.c} f={self.f}")
        if self.u < 1 or len(self.n) != self.u:
            raise ValueError(f"HandNetConfig: need len(n) == u >= 1, got u={self.u} n={self.n}")
        if self.s < 1 or self.n_classes < 2 or any(k < 1 for k in self.f + self.n):
            raise ValueError(f"HandNetConfig: sizes must be positive and n_classes >= 2: {self}")
        if feature_side(self.f) < 1:
            raise ValueError(f"HandNetConfig: kernels {self.f} leave no feature map of a {INPUT_SIZE}px input")

    def to_dict(self) -> dict[str, Any]:
        """Plain data, stored in the weights' metadata."""
        d = asdict(self)
        d["f"], d["n"] = list(self.f), list(self.n)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "HandNetConfig":
        """Inverse of to_dict."""
        return cls(c=int(d["c"]), f=tuple(d["f"]), s=int(d["s"]), u=int(d["u"]), n=tuple(d["n"]),
                   n_classes=int(d.get("n_classes", 2)))

    def label(self) -> str:
        """Table 1 style: C/F/S/U/N."""
        return f"{self.c}/({', '.join(map(str, self.f))})/{self.s}/{self.u}/({', '.join(map(str, self.n))})"


def feature_side(kernels: tuple[int, ...], side: int = INPUT_SIZE) -> int:
    """Side of the last feature map: each layer is a valid conv then a floor 2×2 max-pool."""
    for k in kernels:
        side = (side - k + 1) // 2
    return side


def tensor_shapes(config: HandNetConfig) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every tensor of a HandNet's state dict (its `layers` Sequential)."""
    shapes: dict[str, tuple[int, ...]] = {}
    i, channels = 0, 1
    for k in config.f:  # Conv2d, ReLU, MaxPool2d
        shapes[f"layers.{i}.weight"], shapes[f"layers.{i}.bias"] = (config.s, channels, k, k), (config.s,)
        i, channels = i + 3, config.s
    i += 1  # Flatten
    width = config.s * feature_side(config.f) ** 2
    for units in (*config.n, config.n_classes):  # Linear (+ ReLU for the hidden layers)
        shapes[f"layers.{i}.weight"], shapes[f"layers.{i}.bias"] = (units, width), (units,)
        i, width = i + 2, units
    return shapes


def grid() -> list[HandNetConfig]:
    """Every configuration of the §3.3 hyper-parameter space (F and N per layer)."""
    out = []
    for c in (1, 2):
        for f in _product((3, 5), c):
            for s in (8, 16, 32):
                for u in (1, 2):
                    for n in _product((80, 120, 160), u):
                        out.append(HandNetConfig(c=c, f=f, s=s, u=u, n=n))
    return out


def _product(values: tuple[int, ...], r: int) -> list[tuple[int, ...]]:
    if r == 0:
        return [()]
    return [(v,) + rest for v in values for rest in _product(values, r - 1)]

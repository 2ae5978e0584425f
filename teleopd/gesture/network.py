"""The shipped MCCNN at run time: its safetensors header checked, its ONNX graph run without torch."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from teleopd.onnxnet import OnnxModelError, OnnxNet
from teleopd.stages.loading import ModelFileError, read_header

__all__ = ["ARCH_NAME", "ARCH_VERSION", "CLASSES", "SHIPPED", "SHIPPED_TELEOP", "ArchitectureError", "GestureNet",
           "architecture", "feature_side", "load", "tensor_shapes"]

CLASSES = ("circle", "point_left", "point_right", "stop", "turn_around", "stand")
SHIPPED = Path(__file__).parent / "weights" / "mccnn.safetensors"
# The alternative trained with teleoperation as "no command": far fewer events while operating, fewer gestures.
SHIPPED_TELEOP = Path(__file__).parent / "weights" / "mccnn_teleop.safetensors"
ARCH_NAME = "teleopd.gesture.MCCNN"
ARCH_VERSION = "1"


class ArchitectureError(ValueError):
    """A weights file does not hold the architecture this code builds; the message says what differs."""


def feature_side(size: int, kernels: tuple[int, int], pool: int) -> int:
    """Side of each final feature map (100 → 96 → 19 → 16 → 3 with Table I)."""
    s = size
    for k in kernels:
        s = (s - k + 1) // pool
    return s


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(","))


def architecture(meta: dict[str, str], path: Path | str) -> dict:
    """The MCCNN keyword arguments a weights file's metadata declares; ArchitectureError when not ours."""
    if meta.get("architecture") != ARCH_NAME or meta.get("version") != ARCH_VERSION:
        raise ArchitectureError(
            f"{path}: holds architecture {meta.get('architecture')!r} v{meta.get('version')!r}, "
            f"this code loads {ARCH_NAME!r} v{ARCH_VERSION}"
        )
    try:
        return {"classes": tuple(meta["classes"].split(",")), "depth": int(meta["depth"]),
                "filters": _ints(meta["filters"]), "kernels": _ints(meta["kernels"]), "pool": int(meta["pool"]),
                "hidden": int(meta["hidden"]), "size": int(meta["size"])}
    except (KeyError, ValueError) as e:
        raise ArchitectureError(f"{path}: architecture metadata incomplete or malformed ({e})") from e


def temperature(meta: dict[str, str], path: Path | str) -> float:
    """The fitted calibration temperature (1.0 when none); ArchitectureError when not a positive number."""
    try:
        t = float(meta.get("temperature", "1.0"))
    except ValueError as e:
        raise ArchitectureError(f"{path}: temperature {meta['temperature']!r} is not a number") from e
    if not (np.isfinite(t) and t > 0):
        raise ArchitectureError(f"{path}: temperature must be a positive number, got {t}")
    return t


def tensor_shapes(classes, depth, filters, kernels, pool, hidden, size) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every tensor of an MCCNN's state dict."""
    shapes: dict[str, tuple[int, ...]] = {}
    for c in range(3):  # image, Sobel-x, Sobel-y: Conv2d, pool, tanh, Conv2d, pool, tanh
        shapes[f"channels.{c}.0.weight"] = (filters[0], depth, kernels[0], kernels[0])
        shapes[f"channels.{c}.0.bias"] = (filters[0],)
        shapes[f"channels.{c}.3.weight"] = (filters[1], filters[0], kernels[1], kernels[1])
        shapes[f"channels.{c}.3.bias"] = (filters[1],)
    shapes["hidden.weight"] = (hidden, 3 * filters[1] * feature_side(size, kernels, pool) ** 2)
    shapes["hidden.bias"] = (hidden,)
    shapes["output.weight"], shapes["output.bias"] = (len(classes), hidden), (len(classes),)
    return shapes


class GestureNet:
    """A checked MCCNN weights file and its ONNX graph: class probabilities of uint8 motion windows."""

    def __init__(self, net: OnnxNet, arch: dict, temperature: float, path: str = "") -> None:
        self.net = net
        self.classes: tuple[str, ...] = arch["classes"]
        self.depth, self.size = arch["depth"], arch["size"]
        self.temperature = temperature
        self.path = path

    def classify_batch(self, images: list[np.ndarray]) -> list[np.ndarray]:
        """Class probabilities of several uint8 (size, size) motion windows (teleopd.batching's batch call)."""
        # One window per pass: on onnxruntime 8 single passes take 0.82x the time of one pass of 8, and buffers
        # of one size keep glibc's heap from growing to the largest batch seen (+30 MiB with eight bindings).
        return [self._probabilities(image) for image in images]

    def _probabilities(self, image: np.ndarray) -> np.ndarray:
        x = np.asarray(image, dtype=np.float32)[None, None] / np.float32(255.0)
        logits = self.net(x)[0]
        e = np.exp(logits - logits.max())
        return e / e.sum()


def load(path: str | Path = "", runtime: str = "") -> GestureNet:
    """Load a model ("" = the shipped one) on `runtime` (teleopd.onnxnet), refusing a file of another architecture."""
    path = Path(path) if path else SHIPPED
    if not path.is_file():
        raise FileNotFoundError(f"gesture model {path}: no such file")
    try:
        meta, shapes = read_header(path)
    except ModelFileError as e:
        raise ArchitectureError(str(e)) from None
    arch = architecture(meta, path)
    expected = tensor_shapes(**arch)
    got = {k: tuple(v) for k, v in shapes.items()}
    if expected != got:
        diff = sorted(set(expected.items()) ^ set(got.items()))
        raise ArchitectureError(f"{path}: tensors do not match the declared architecture: {diff[:4]}")
    t = temperature(meta, path)
    try:
        net = OnnxNet(path, runtime)
    except OnnxModelError as e:
        raise ArchitectureError(str(e)) from None
    return GestureNet(net, arch, t, str(path))

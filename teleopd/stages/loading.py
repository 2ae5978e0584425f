"""Recognition stages that load after READY: their weights' headers are checked at start, the models in a thread.

OpenCV, the ONNX runtime and the two CNNs are most of the daemon's start-up. With `lazy_recognition` the daemon
announces READY once the command path (user, arm: URDF and IK) is built; the hand and gesture stages are
built meanwhile in a thread, and stand-ins take their place until then: the hand stand-in publishes a
HandState with reason "loading" (raw unknown, the gripper stays where it is), the gesture stand-in emits
no events. A weights file that is missing or not the architecture's is still refused before READY: its
safetensors header is read here, and its ONNX graph (teleopd.onnxnet) must exist and be derived from it.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

from .. import messages
from ..config import BindingConfig, GestureConfig, HandConfig
from ..hand.settings import mismatch, trained_settings
from ..hand.shipped import weights_path
from ..onnxnet import OnnxModelError, check_onnx
from ..pipeline import Frame

__all__ = ["ModelFileError", "LoadingHand", "LoadingGesture", "check_headers", "read_header"]

GESTURE_DEFAULT = Path(__file__).parents[1] / "gesture" / "weights" / "mccnn.safetensors"
HAND_FORMAT = "teleopd.hand/1"  # teleopd.hand.classifier.FORMAT
GESTURE_ARCHITECTURE = ("teleopd.gesture.MCCNN", "1")  # teleopd.gesture.model.ARCH_NAME, ARCH_VERSION
MAX_HEADER = 100_000_000  # the safetensors format's own limit on the header


class ModelFileError(ValueError):
    """A configured weights file that is missing, not safetensors, or not the architecture it must hold."""


def read_header(path: Path) -> tuple[dict[str, str], dict[str, list[int]]]:
    """(metadata, tensor name -> shape) from a safetensors file's header, without reading its tensors."""
    try:
        with open(path, "rb") as f:
            raw = f.read(8)
            if len(raw) < 8:
                raise ModelFileError(f"{path}: not a safetensors file (shorter than its header length)")
            (size,) = struct.unpack("<Q", raw)
            if not 2 <= size <= MAX_HEADER:
                raise ModelFileError(f"{path}: not a safetensors file (header length {size})")
            text = f.read(size)
    except OSError as e:
        raise ModelFileError(f"{path}: cannot be read ({e.strerror})") from None
    try:
        header = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelFileError(f"{path}: not a safetensors file (header is not JSON: {e})") from None
    if not isinstance(header, dict):
        raise ModelFileError(f"{path}: not a safetensors file (header is not a JSON object)")
    meta = header.pop("__metadata__", None) or {}
    try:
        shapes = {name: list(t["shape"]) for name, t in header.items()}
    except (TypeError, KeyError):
        raise ModelFileError(f"{path}: not a safetensors file (a tensor entry has no shape)") from None
    return meta, shapes


def check_hand(cfg: HandConfig) -> None:
    """Refuse a hand model file that HandClassifier.load would refuse for its header or its preprocessing."""
    path = weights_path(cfg.model)
    if not path.is_file():
        raise ModelFileError(f"hand.model {path}: hand model weights not found")
    meta, shapes = read_header(path)
    if meta.get("format") != HAND_FORMAT:
        raise ModelFileError(f"hand.model {path}: metadata format is {meta.get('format')!r}, expected {HAND_FORMAT!r}")
    if not shapes:
        raise ModelFileError(f"hand.model {path}: holds no tensors")
    try:
        json.loads(meta["architecture"])
        representation = meta["representation"]
    except (KeyError, ValueError) as e:
        raise ModelFileError(f"hand.model {path}: bad or missing architecture metadata ({e})") from None
    problem = mismatch(representation, meta.get("orient", "none"), trained_settings(meta), cfg)
    if problem is not None:
        raise ModelFileError(f"hand.model {path}: {problem}")
    _check_graph("hand.model", path)


def check_gesture(cfg: GestureConfig) -> None:
    """Refuse a gesture model file that teleopd.gesture.model.load would refuse for its header."""
    path = Path(cfg.model) if cfg.model else GESTURE_DEFAULT
    if not path.is_file():
        raise ModelFileError(f"gesture.model {path}: no such file")
    meta, shapes = read_header(path)
    found = (meta.get("architecture"), meta.get("version"))
    if found != GESTURE_ARCHITECTURE:
        raise ModelFileError(f"gesture.model {path}: holds architecture {found[0]!r} v{found[1]!r}, "
                             f"this code loads {GESTURE_ARCHITECTURE[0]!r} v{GESTURE_ARCHITECTURE[1]}")
    missing = [k for k in ("classes", "depth", "filters", "kernels", "pool", "hidden", "size") if k not in meta]
    if missing or not shapes:
        raise ModelFileError(f"gesture.model {path}: architecture metadata incomplete (missing {missing})")
    _check_graph("gesture.model", path)


def _check_graph(key: str, path: Path) -> None:
    try:
        check_onnx(path)
    except OnnxModelError as e:
        raise ModelFileError(f"{key}: {e}") from None


def check_headers(binding: BindingConfig) -> None:
    """Before READY: the binding's enabled recognition models have valid weights files and their ONNX graphs."""
    if binding.hand.enabled:
        check_hand(binding.hand)
    if binding.gesture.enabled:
        check_gesture(binding.gesture)


class LoadingHand:
    """Stands in for the hand stage while its model loads: HandState says "loading", the gripper keeps its state."""

    name = "hand"
    loading = True

    def __init__(self, binding: BindingConfig):
        self.side = binding.hand.side

    def run(self, frame: Frame) -> None:
        if frame.body_id is None:
            return
        frame.outputs.append(("hand", messages.make(
            "teleop.HandState", sensor_id=frame.sensor_id, seq=frame.seq, stamp_ns=frame.stamp_ns,
            body_id=frame.body_id, hand=self.side, raw="unknown", p_closed=0.0, filtered="open",
            reason="loading")))

    def status(self) -> dict:
        return {"hand_filtered": "open", "hand_model": "loading"}


class LoadingGesture:
    """Stands in for the gesture stage while its model loads: no events."""

    name = "gesture"
    loading = True

    def run(self, frame: Frame) -> None:
        pass

    def status(self) -> dict:
        return {"last_gesture": None}

"""The shipped CNNs at run time: ONNX graphs derived from their safetensors weights, run without torch.

The safetensors file is the model (weights, architecture, calibration, metrics); its `.onnx` sibling is
derived from it by `tools/export_models.py` (and by every save of a trained model) and records the
SHA-256 of the safetensors file it came from, so a retrained model with a stale graph is refused by name.
The graph runs on onnxruntime when it is installed (the `inference` extra: 4-5x faster than OpenCV on the
gesture CNN), otherwise on OpenCV's DNN module, which the daemon loads for the hand crop anyway.
"""

from __future__ import annotations

import hashlib
import importlib.util
import threading
from pathlib import Path

import numpy as np

__all__ = ["DIGEST_KEY", "EXPORT_COMMAND", "RUNTIMES", "OnnxModelError", "OnnxNet", "check_onnx",
           "default_runtime", "onnx_path", "read_metadata", "weights_digest"]

RUNTIMES = ("onnxruntime", "opencv")
DIGEST_KEY = "teleopd.weights_sha256"  # ONNX metadata_props key: the safetensors file the graph was made from
EXPORT_COMMAND = "python tools/export_models.py"
_METADATA_PROPS = 14  # onnx.proto: ModelProto.metadata_props (StringStringEntryProto key = 1, value = 2)


class OnnxModelError(ValueError):
    """An ONNX graph that is missing, unreadable or derived from other weights than the configured ones."""


def onnx_path(weights: str | Path) -> Path:
    """Where the graph derived from a weights file lives: beside it, `.onnx` for `.safetensors`."""
    return Path(weights).with_suffix(".onnx")


def weights_digest(weights: str | Path) -> str:
    """SHA-256 (hex) of a weights file's bytes."""
    with open(weights, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _varint(buf: memoryview, i: int) -> tuple[int, int]:
    out = shift = 0
    while True:
        b = buf[i]
        i += 1
        out |= (b & 0x7F) << shift
        if b < 0x80:
            return out, i
        shift += 7


def _fields(buf: memoryview):
    """(field number, value) of one protobuf message; length-delimited values as memoryviews."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        wire = key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 2:
            n, i = _varint(buf, i)
            if i + n > len(buf):
                raise ValueError("truncated field")
            value, i = buf[i:i + n], i + n
        elif wire in (1, 5):
            n = 8 if wire == 1 else 4
            value, i = buf[i:i + n], i + n
        else:
            raise ValueError(f"wire type {wire}")
        yield key >> 3, value


def read_metadata(path: str | Path) -> dict[str, str]:
    """An ONNX file's metadata_props, read from its protobuf wire format (no onnx package at run time)."""
    try:
        buf = memoryview(Path(path).read_bytes())
        meta = {}
        for field, value in _fields(buf):
            if field == _METADATA_PROPS and isinstance(value, memoryview):
                entry = dict(_fields(value))
                meta[bytes(entry.get(1, b"")).decode()] = bytes(entry.get(2, b"")).decode()
        return meta
    except (OSError, ValueError, IndexError, UnicodeDecodeError) as e:
        raise OnnxModelError(f"{path}: not a readable ONNX file ({e})") from None


def check_onnx(weights: str | Path) -> Path:
    """The graph derived from `weights`; OnnxModelError naming it and the command when missing or stale."""
    path = onnx_path(weights)
    regenerate = f"regenerate it with `{EXPORT_COMMAND} {weights}`"
    if not path.is_file():
        raise OnnxModelError(f"{path}: ONNX graph of {Path(weights).name} not found; {regenerate}")
    made_from = read_metadata(path).get(DIGEST_KEY)
    if made_from != weights_digest(weights):
        raise OnnxModelError(f"{path}: ONNX graph was exported from other weights than {weights} "
                             f"(stale after retraining?); {regenerate}")
    return path


def default_runtime() -> str:
    """onnxruntime when installed, else OpenCV."""
    return "onnxruntime" if importlib.util.find_spec("onnxruntime") else "opencv"


class OnnxNet:
    """A checked graph with one float32 input and one output (logits), on onnxruntime or OpenCV's DNN module."""

    def __init__(self, weights: str | Path, runtime: str = "") -> None:
        self.path = check_onnx(weights)
        self.runtime = runtime or default_runtime()
        if self.runtime == "onnxruntime":
            import onnxruntime as ort

            opts = ort.SessionOptions()
            # One small graph per call from one worker thread: a thread pool only adds hand-over and
            # spin-waits on a shared 2-core host.
            opts.intra_op_num_threads = opts.inter_op_num_threads = 1
            # No memory arena or planned buffers: the arena keeps the peak of every batch size seen (+27 MiB
            # by batch 8 of the gesture CNN), for no measurable speed on these small graphs.
            opts.enable_cpu_mem_arena = opts.enable_mem_pattern = False
            opts.log_severity_level = 3
            self._session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
            self._input = self._session.get_inputs()[0].name
        elif self.runtime == "opencv":
            import cv2

            self._net = cv2.dnn.readNetFromONNX(str(self.path))
            self._lock = threading.Lock()  # a cv2.dnn.Net keeps its input and blobs between calls
        else:
            raise ValueError(f"runtime {self.runtime!r}, expected one of {RUNTIMES}")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The graph's output for a float32 batch x (B, channels, H, W)."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if self.runtime == "onnxruntime":
            return self._session.run(None, {self._input: x})[0]
        with self._lock:
            self._net.setInput(x)
            return self._net.forward().copy()

"""The shipped hand weights and how `hand.model` names them (light: neither the runtime nor OpenCV)."""

from __future__ import annotations

from pathlib import Path

WEIGHTS_DIR = Path(__file__).parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "hand_default.safetensors"
# The default model fine-tuned at RealSense D435 and Azure Kinect noise too, for those sensors' bindings
# (docs/results/hand.md, rule 21); Kinect v1 bindings keep the default.
D435_AZURE_WEIGHTS = WEIGHTS_DIR / "hand_d435_azure.safetensors"


def weights_path(model: str | Path | None) -> Path:
    """`hand.model` as a file: "" = the default weights; the bare name of a shipped file
    ("hand_d435_azure.safetensors") = that file; anything else is a path."""
    if not model:
        return DEFAULT_WEIGHTS
    path = Path(model)
    shipped = WEIGHTS_DIR / path.name
    return shipped if str(model) == path.name and shipped.is_file() else path

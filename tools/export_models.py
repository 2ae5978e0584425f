"""Regenerate the ONNX graphs the daemon runs from their safetensors weights (torch + onnx: the `tools` extra).

    .venv/bin/python tools/export_models.py                      # the shipped hand and gesture models
    .venv/bin/python tools/export_models.py path/to/other.safetensors

Each graph is written beside its weights (`.onnx` for `.safetensors`); training tools write it on every save.
"""

from __future__ import annotations

import argparse

from teleopd.export import export
from teleopd.gesture.network import SHIPPED as GESTURE
from teleopd.hand.shipped import D435_AZURE_WEIGHTS as HAND_D435_AZURE
from teleopd.hand.shipped import DEFAULT_WEIGHTS as HAND


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("weights", nargs="*", help="hand or gesture .safetensors files (default: the shipped ones)")
    args = ap.parse_args()
    for weights in args.weights or [HAND, HAND_D435_AZURE, GESTURE]:
        print(f"{weights} -> {export(weights)}")


if __name__ == "__main__":
    main()

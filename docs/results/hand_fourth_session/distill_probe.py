"""Fourth-session run: distil the ceiling probe (ceiling.py's saved VGG) into the shipped architecture.

    .venv/bin/python docs/results/hand_fourth_session/distill_probe.py data/kd/ceiling_w16.safetensors \
        --out data/kd/hand_kd_probe.safetensors

The shipped model's exact recipe (data, 16 epochs, seed 0, augmentation) with train_hand.py's distillation
(w = 0.5, T = 2, flip-averaged soft labels); then compare with docs/results/hand_third_session/paired.py.
"""
import argparse, dataclasses, json, sys, time
from pathlib import Path
import torch
from safetensors.torch import load_file
ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT)); sys.path.insert(0, str(ROOT / "tools")); sys.path.insert(0, str(Path(__file__).parent))
from teleopd.config import HandConfig
from teleopd.hand import dataset
from teleopd.hand.classifier import HandClassifier, save_weights
from teleopd.hand.crop import crop_settings
from teleopd.hand.train import TrainBudget, train_model
from train_hand import training_set
from ceiling import EXTRA, vgg


ap = argparse.ArgumentParser()
ap.add_argument("probe")
ap.add_argument("--width", type=int, default=16)
ap.add_argument("--epochs", type=int, default=16)
ap.add_argument("--out", required=True)
args = ap.parse_args()
torch.set_num_threads(1)
teacher = vgg(args.width)
teacher.load_state_dict(load_file(args.probe))
shipped = HandClassifier.load()
cfg = dataclasses.replace(HandConfig(), representation=shipped.representation, **shipped.preprocessing)
t0 = time.perf_counter()
x, y = training_set(dataset.load(ROOT / "data/hand20k_v2.npz", cfg), [str(ROOT / f"data/{n}.npz") for n in EXTRA], cfg)
budget = TrainBudget(epochs=args.epochs, lr=2e-3, seed=0)
model = train_model(shipped.config, x, y, budget, desc="distil", teacher=teacher)
info = {"teacher": args.probe, "budget": dataclasses.asdict(budget), "train_samples": len(y),
        "seconds": round(time.perf_counter() - t0, 1)}
save_weights(model, args.out, shipped.representation, crop_settings(cfg), {"metrics": info})
print(json.dumps(info))

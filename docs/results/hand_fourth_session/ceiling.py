"""Fourth-session probe: is 50x50 input or the Table 1 family the limit? A much larger CNN (not shipped).

    .venv/bin/python docs/results/hand_fourth_session/ceiling.py --width 16 --epochs 10 --threads 2 \
        --out data/kd/ceiling_w16.safetensors

Trains a VGG-style network (three blocks of two 3x3 conv + batch norm + ReLU, 2x2 max-pool; widths w, 2w,
4w; dropout 0.3, dense 256) on the shipped model's exact training crops and augmentation, then reports
held-out accuracy on seeds 0, 2, 3, 4 (pooled) and on seeds 5, 6 (people no model was trained on).
"""
import argparse, dataclasses, json, sys, time
from pathlib import Path
import numpy as np, torch
from torch import nn
ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT)); sys.path.insert(0, str(ROOT / "tools"))
from safetensors.torch import save_file
from teleopd.config import HandConfig
from teleopd.hand import dataset
from teleopd.hand.classifier import HandClassifier
from teleopd.hand.train import TrainBudget, predict, train_model
from train_hand import training_set

EXTRA = ["hand_pnp_train_v3", "hand20k_seed1", "hand10k_seed2", "hand20k_seed3", "hand20k_seed4"]
HELD = {"seeds 0/2/3/4": ["hand20k_v2", "hand10k_seed2", "hand20k_seed3", "hand20k_seed4"],
        "seeds 5/6": ["hand20k_seed5", "hand20k_seed6"]}


def vgg(w: int) -> nn.Module:
    def block(i, o):
        return [nn.Conv2d(i, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(), nn.Conv2d(o, o, 3, padding=1),
                nn.BatchNorm2d(o), nn.ReLU(), nn.MaxPool2d(2)]
    return nn.Sequential(*block(1, w), *block(w, 2 * w), *block(2 * w, 4 * w), nn.Flatten(), nn.Dropout(0.3),
                         nn.Linear(4 * w * 6 * 6, 256), nn.ReLU(), nn.Dropout(0.3), nn.Linear(256, 2))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    shipped = HandClassifier.load()
    cfg = dataclasses.replace(HandConfig(), representation=shipped.representation, **shipped.preprocessing)
    t0 = time.perf_counter()
    x, y = training_set(dataset.load(ROOT / "data/hand20k_v2.npz", cfg), [str(ROOT / f"data/{n}.npz") for n in EXTRA], cfg)
    model = vgg(args.width)
    print(f"{len(y)} training crops; {sum(p.numel() for p in model.parameters()):,} weights", flush=True)
    model = train_model(model, x, y, TrainBudget(epochs=args.epochs, lr=2e-3, seed=0), desc=f"vgg{args.width}")
    res = {"width": args.width, "epochs": args.epochs, "train_seconds": round(time.perf_counter() - t0, 1)}
    sub = np.random.default_rng(0).choice(len(y), 12000, replace=False)
    res["train_subsample_accuracy"] = float(((predict(model, x[sub]) >= .5) == y[sub]).mean())
    for group, names in HELD.items():
        right, right_shipped = [], []
        for name in names:
            d = dataset.load(ROOT / f"data/{name}.npz", cfg)
            m = (d["split"] == 1) & d["ok"]
            right.append((predict(model, d["image"][m]) >= .5) == d["label"][m])
            right_shipped.append((shipped.predict_batch(d["image"][m]) >= .5) == d["label"][m])
        r, rs = np.concatenate(right), np.concatenate(right_shipped)
        res[group] = {"crops": len(r), "accuracy": float(r.mean()), "shipped": float(rs.mean()),
                      "only_probe_right": int((r & ~rs).sum()), "only_shipped_right": int((~r & rs).sum())}
    print(json.dumps(res, indent=1))
    if args.out:
        save_file({k: v.contiguous() for k, v in model.state_dict().items()}, args.out, metadata={"probe": json.dumps(res)})


if __name__ == "__main__":
    main()

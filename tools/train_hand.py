"""Train one HandNet on a synthetic hand dataset with a cross-subject split; optionally save weights.

    .venv/bin/python tools/train_hand.py --data data/hand40k.npz --arch "2/(3,5)/32/2/(160,160)" \
        --epochs 6 --out teleopd/hand/weights/hand_default.safetensors

The split is the dataset's own (`split`: the last 20% of subjects are test), so no person in the
test set is ever seen in training. Seeds are fixed; torch runs on --threads CPU threads (default 1).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
import torch

from teleopd.config import HandConfig
from teleopd.hand import model as hand_model
from teleopd.hand.classifier import HandClassifier, save_weights
from teleopd.hand.crop import PREPROCESSING, crop_settings
from teleopd.hand.model import HandNetConfig, count_weights
from teleopd_train.hand import dataset
from teleopd_train.hand.train import TrainBudget, accuracy, predict, train_model


def parse_arch(text: str) -> HandNetConfig:
    """'C/(F..)/S/U/(N..)' as in Table 1, e.g. '2/(3,5)/32/2/(160,160)'."""
    m = re.fullmatch(r"\s*(\d)\s*/\s*\(([\d,\s]+)\)\s*/\s*(\d+)\s*/\s*(\d)\s*/\s*\(([\d,\s]+)\)\s*", text)
    if not m:
        raise SystemExit(f"--arch {text!r}: expected C/(F,..)/S/U/(N,..)")
    ints = lambda s: tuple(int(x) for x in s.split(",") if x.strip())  # noqa: E731
    return HandNetConfig(c=int(m[1]), f=ints(m[2]), s=int(m[3]), u=int(m[4]), n=ints(m[5]))


def per_kind(p: np.ndarray, data: dict, mask: np.ndarray) -> dict[str, float]:
    """Accuracy per hand-pose kind (open, fist, thumb_straight, half) on the masked samples."""
    names = [str(k) for k in data["kind_names"]]
    return {name: accuracy(p[data["kind"][mask] == i], data["label"][mask][data["kind"][mask] == i])
            for i, name in enumerate(names) if (data["kind"][mask] == i).any()}


def random_split(data: dict, share: float, seed: int = 0) -> dict:
    """Paper 1 §4.2's protocol: a random `share` of the crops is the test set, their people also train."""
    rng = np.random.default_rng([seed, len(data["label"])])
    return {**data, "split": (rng.random(len(data["label"])) < share).astype(np.uint8)}


def load_crops(path: str, cfg: HandConfig, random_test_share: float = 0.0, progress: bool = False) -> dict:
    """A make_hand_dataset.py file cropped with `cfg`; its own subject split unless random_test_share > 0."""
    data = dataset.load(path, cfg, progress=progress)
    return random_split(data, random_test_share) if random_test_share > 0 else data


def training_set(
    data: dict, extra: list[str], cfg: HandConfig, random_test_share: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Images and labels of `data`'s train split plus every --extra file (scenario crops, other seeds' train splits)."""
    train = (data["split"] == 0) & data["ok"]
    xs, ys = [data["image"][train]], [data["label"][train]]
    for path in extra:
        with np.load(path) as z:
            is_crop_dataset = "crops" in z.files
            if not is_crop_dataset:  # tools/make_hand_scenario_crops.py output
                stored = {k: float(z[k]) if k in z.files else None for k in PREPROCESSING}
                if stored != crop_settings(cfg):
                    raise SystemExit(f"--extra {path}: cropped with {stored}, training uses "
                                     f"{crop_settings(cfg)}: regenerate it")
                xs.append(z[f"image_{cfg.representation}"].astype(np.float32))
                ys.append(z["label"])
        if is_crop_dataset:  # another make_hand_dataset.py seed: other people; its test subjects stay out
            other = load_crops(path, cfg, random_test_share, progress=True)
            keep = other["ok"] & (other["split"] == 0)
            xs.append(other["image"][keep])
            ys.append(other["label"][keep])
    return np.concatenate(xs), np.concatenate(ys)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--arch", default="2/(3,5)/32/2/(160,160)")
    ap.add_argument("--representation", choices=("binarized", "segmented"), default="binarized")
    ap.add_argument(
        "--crop-k", type=float, default=HandConfig().crop_k, help="K of L = K/d (the stored windows allow <= 93)"
    )
    ap.add_argument("--threshold-mm", type=float, default=HandConfig().threshold_mm, help="T of D_min + T")
    ap.add_argument("--occluder-margin-mm", type=float, default=HandConfig().occluder_margin_mm,
                    help="readings this far in front of the hand are occluders (0 = off)")
    ap.add_argument("--surface-step-mm", type=float, default=HandConfig().surface_step_mm,
                    help="D_min over the surface connected to the hand by depth steps <= this (0 = off)")
    ap.add_argument("--extra", action="append", default=[],
                    help="more training data (repeatable): tools/make_hand_scenario_crops.py output, or a "
                         "make_hand_dataset.py file of another seed (other people; its train split is used)")
    ap.add_argument("--also-test", action="append", default=[],
                    help="also report accuracy on the test split of these make_hand_dataset.py files")
    ap.add_argument("--random-split", type=float, default=0.0, metavar="SHARE",
                    help="test on a random SHARE of every crop file's crops, their people also training (paper 1 "
                         "§4.2's 90/10 protocol, for comparison); default: the files' cross-subject split")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--max-train", type=int, default=0, help="subsample the training set (0 = all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--init", default="", help="fine-tune from these .safetensors (same architecture)")
    ap.add_argument(
        "--teacher", default="", help="distil from this .safetensors (same preprocessing, any architecture)"
    )
    ap.add_argument("--distill-weight", type=float, default=TrainBudget().distill_weight)
    ap.add_argument("--distill-temperature", type=float, default=TrainBudget().distill_temperature)
    ap.add_argument("--out", default="", help="write .safetensors here")
    ap.add_argument("--json", default="", help="write the metrics here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = HandConfig(representation=args.representation, crop_k=args.crop_k, threshold_mm=args.threshold_mm,
                     occluder_margin_mm=args.occluder_margin_mm, surface_step_mm=args.surface_step_mm)
    arch = parse_arch(args.arch)
    t0 = time.perf_counter()
    data = load_crops(args.data, cfg, args.random_split, progress=True)
    test = (data["split"] == 1) & data["ok"]
    budget = TrainBudget(epochs=args.epochs, batch=args.batch, lr=args.lr, max_train=args.max_train, seed=args.seed,
                         distill_weight=args.distill_weight, distill_temperature=args.distill_temperature)
    x_train, y_train = training_set(data, args.extra, cfg, args.random_split)
    init = teacher = None
    if args.init:
        init = hand_model.load(args.init)
        if init.config != arch:
            raise SystemExit(f"--init {args.init} is {init.config.label()}, --arch is {arch.label()}")
    if args.teacher:
        loaded = HandClassifier.load(args.teacher)
        if loaded.representation != args.representation or loaded.preprocessing != crop_settings(cfg):
            raise SystemExit(f"--teacher {args.teacher}: trained on {loaded.representation} {loaded.preprocessing}, "
                             f"this run uses {args.representation} {crop_settings(cfg)}")
        teacher = hand_model.load(args.teacher)
    model = train_model(arch, x_train, y_train, budget, desc=arch.label(), init=init, teacher=teacher)
    p = predict(model, data["image"][test])
    metrics = {
        "arch": arch.label(),
        "weights": count_weights(model),
        "representation": args.representation,
        **crop_settings(cfg),
        "test_accuracy": accuracy(p, data["label"][test]),
        "test_samples": int(test.sum()),
        "train_samples": int(min(len(y_train), args.max_train or len(y_train))),
        "extra": args.extra,
        "test_subjects": sorted(int(s) for s in np.unique(data["subject"][test])),
        "per_kind": per_kind(p, data, test),
        "unknown_crops": int((~data["ok"]).sum()),
        "budget": dataclasses.asdict(budget),
        "init": args.init,
        "teacher": args.teacher,
        "split": f"random {args.random_split:g}" if args.random_split else "by subject",
        "data": str(args.data),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    for path in args.also_test:
        other = load_crops(path, cfg, args.random_split)
        m = (other["split"] == 1) & other["ok"]
        po = predict(model, other["image"][m])
        metrics.setdefault("also_test", {})[str(path)] = {
            "accuracy": accuracy(po, other["label"][m]), "samples": int(m.sum()),
            "per_kind": per_kind(po, other, m)}
    print(json.dumps(metrics, indent=1))
    if args.out:
        save_weights(model, args.out, args.representation, crop_settings(cfg),
                     {"test_accuracy": f"{metrics['test_accuracy']:.5f}", "metrics": metrics})
        print(f"wrote {args.out}")
    if args.json:
        Path(args.json).write_text(json.dumps(metrics, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

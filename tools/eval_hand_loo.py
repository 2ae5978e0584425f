"""Leave-one-renderer-out / leave-one-sensor-profile-out hand accuracy, split by subject; calibration.

    .venv/bin/python tools/eval_hand_loo.py --data data/var_*.npz --hold-renderer ellipsoid \
        --hold-profile azure_kinect_nfov --epochs 12 --json data/loo_ellipsoid_azure.json
    .venv/bin/python tools/eval_hand_loo.py --data data/var_*.npz --epochs 12 \
        --out teleopd/hand/weights/hand_default.safetensors          # no hold-out: the model to ship

Every --data file is one `make_hand_dataset.py --variety` file (one renderer, one sensor profile,
its own people). Training uses the train split (subjects) of the files whose renderer is not
--hold-renderer and whose profile is not --hold-profile. Reported, each for the model trained here
and for --compare (default: the shipped model) on the very same crops:
  held_out_renderer  every crop of the held-out renderer's files at the training profiles
  held_out_profile   every crop of the training renderers' files at the held-out profile
  held_out_both      the held-out renderer at the held-out profile
  test_subjects      the test split (people never trained on) of the training files
The temperature is fitted on test_subjects, so ECE is reported on the held-out sets only, before
and after scaling; abstention (calibrated confidence < --uncertain-below, or a crop outside the
training crops' foreground range) is reported as the share abstained and the accuracy of the rest.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from teleopd.config import HandConfig
from teleopd.hand.classifier import HandClassifier, save_weights
from teleopd.hand.crop import ORIENTS, crop_settings
from teleopd.hand.model import count_weights
from teleopd.hand.model import load as load_hand_net
from teleopd_train.hand import calibration, dataset
from teleopd_train.hand.randomize import DepthRandomization
from teleopd_train.hand.train import TrainBudget, accuracy, predict, train_model

ARCH_DEFAULT = "2/(3,5)/16/2/(160,80)"


def parse_arch(text: str):
    """C/(F..)/S/U/(N..) as in paper 1's Table 1."""
    import re

    from teleopd.hand.model import HandNetConfig

    m = re.fullmatch(r"\s*(\d)\s*/\s*\(([\d,\s]+)\)\s*/\s*(\d+)\s*/\s*(\d)\s*/\s*\(([\d,\s]+)\)\s*", text)
    if not m:
        raise SystemExit(f"--arch {text!r}: expected C/(F,..)/S/U/(N,..)")
    ints = lambda s: tuple(int(x) for x in s.split(",") if x.strip())  # noqa: E731
    return HandNetConfig(c=int(m[1]), f=ints(m[2]), s=int(m[3]), u=int(m[4]), n=ints(m[5]))


def load_files(paths: list[str], cfg: HandConfig) -> list[dict]:
    """Each file cropped with cfg, with its renderer and profile."""
    out = []
    for p in paths:
        d = dataset.load(p, cfg, progress=True)
        if "renderer" not in d:
            raise SystemExit(f"{p}: not a make_hand_dataset.py --variety file (no renderer/profile)")
        d["path"], d["renderer"], d["profile"] = p, str(d["renderer"]), str(d["profile"])
        out.append(d)
    return out


def randomized_copies(files: list[dict], pick, cfg: HandConfig, copies: int,
                      seed: int) -> tuple[np.ndarray, np.ndarray]:
    """`copies` domain-randomized crops of every train-split window of the picked files."""
    xs, ys = [np.zeros((0, 50, 50), np.float32)], [np.zeros(0, np.uint8)]
    for fi, d in enumerate(files):
        if not pick(d):
            continue
        m = d["split"] == 0
        part = {k: d[k][m] for k in ("crops", "scale", "origin", "hand_depth_m", "hand_uv", "elbow_uv") if k in d}
        part["sensor"] = d["sensor"]
        for c in range(copies):
            images, ok, _ = dataset.crop_all(part, cfg, progress=True, randomization=DepthRandomization(),
                                             seed=seed * 1_000_003 + 1000 * fi + c)
            xs.append(images[ok])
            ys.append(d["label"][m][ok])
    return np.concatenate(xs), np.concatenate(ys)


def gather(files: list[dict], pick, split: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Images and labels of the usable crops of the picked files (split None = every crop)."""
    xs, ys = [np.zeros((0, 50, 50), np.float32)], [np.zeros(0, np.uint8)]
    for d in files:
        if pick(d):
            m = d["ok"] & (True if split is None else d["split"] == split)
            xs.append(d["image"][m])
            ys.append(d["label"][m])
    return np.concatenate(xs), np.concatenate(ys)


def report(p: np.ndarray, y: np.ndarray, temperature: float, fg: tuple[float, float], images: np.ndarray,
           uncertain_below: float) -> dict:
    """Accuracy, ECE before/after scaling, and abstention on one set."""
    if not len(y):
        return {"crops": 0}
    q = calibration.scale(p, temperature)
    share = (images.reshape(len(images), -1) > 0).mean(1)
    keep = (np.maximum(q, 1 - q) >= uncertain_below) & (share >= fg[0]) & (share <= fg[1])
    return {"crops": int(len(y)), "accuracy": accuracy(p, y), "ece_raw": calibration.ece(p, y),
            "ece_calibrated": calibration.ece(q, y), "abstained": float(1 - keep.mean()),
            "accuracy_kept": accuracy(p[keep], y[keep]) if keep.any() else float("nan"),
            "reliability_calibrated": calibration.reliability(q, y)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--extra", action="append", default=[],
                    help="more training crops (tools/make_hand_scenario_crops.py output), always trained on")
    ap.add_argument("--hold-renderer", default="")
    ap.add_argument("--hold-profile", default="")
    ap.add_argument("--arch", default=ARCH_DEFAULT)
    ap.add_argument("--representation", choices=("binarized", "segmented"), default="segmented")
    ap.add_argument("--orient", choices=ORIENTS, default="none", help="hand.orient of the crops")
    ap.add_argument("--randomize", type=int, default=0,
                    help="add this many domain-randomized copies of every training window (0: none)")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--uncertain-below", type=float, default=HandConfig().uncertain_below)
    ap.add_argument("--compare", default="", help="also score this .safetensors (default: the shipped model)")
    ap.add_argument("--out", default="", help="write the trained model (with its temperature) here")
    ap.add_argument("--model", default="", help="score this .safetensors (trained by an earlier --out run with the "
                                               "same --data/--hold-* and training files) instead of training")
    ap.add_argument("--json", default="")
    ap.add_argument("--png", default="", help="reliability plot of the held-out sets")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    cfg = HandConfig(representation=args.representation, orient=args.orient)
    files = load_files(args.data, cfg)
    hr, hp = args.hold_renderer, args.hold_profile
    trained_on = lambda d: d["renderer"] != hr and d["profile"] != hp  # noqa: E731
    x, y = gather(files, trained_on, 0)
    if args.randomize and not args.model:
        xr, yr = randomized_copies(files, trained_on, cfg, args.randomize, args.seed)
        x, y = np.concatenate([x, xr]), np.concatenate([y, yr])
    for path in args.extra:
        with np.load(path) as z:
            stored = {k: float(z[k]) for k in crop_settings(cfg)}
            if stored != crop_settings(cfg):
                raise SystemExit(f"--extra {path}: cropped with {stored}, this run uses {crop_settings(cfg)}")
            key = f"image_{cfg.representation}" + ("" if cfg.orient == "none" else f"_{cfg.orient}")
            x = np.concatenate([x, z[key].astype(np.float32)])
            y = np.concatenate([y, z["label"]])
    sets = {
        "test_subjects": gather(files, trained_on, 1),
        "held_out_renderer": gather(files, lambda d: d["renderer"] == hr and d["profile"] != hp, None),
        "held_out_profile": gather(files, lambda d: d["renderer"] != hr and d["profile"] == hp, None),
        "held_out_both": gather(files, lambda d: d["renderer"] == hr and d["profile"] == hp, None),
    }
    trained = {"train_crops": int(len(y)), "epochs": args.epochs, "randomized_copies": args.randomize,
               "trained_on": [d["path"] for d in files if trained_on(d)] + args.extra}
    if args.model:
        loaded = HandClassifier.load(args.model)
        # how the scored model was trained (its files may differ from --data): what its training run wrote
        metrics = json.loads(loaded.metadata.get("metrics", "{}"))
        trained = {k: metrics.get(k, trained[k]) for k in trained}
        if (loaded.representation, loaded.orient) != (args.representation, args.orient):
            raise SystemExit(f"--model {args.model}: {loaded.representation}/{loaded.orient} crops, "
                             f"this run {args.representation}/{args.orient}")
        model, arch, temperature, fg = load_hand_net(args.model), loaded.config, loaded.temperature, loaded.fg_range
    else:
        arch = parse_arch(args.arch)
        budget = TrainBudget(epochs=args.epochs, lr=args.lr, seed=args.seed)
        model = train_model(arch, x, y, budget, desc=arch.label())
        fg = calibration.foreground_range(x)
        p_cal = predict(model, sets["test_subjects"][0])
        temperature = calibration.fit_temperature(p_cal, sets["test_subjects"][1])
    compare = HandClassifier.load(args.compare or None)
    ccfg = HandConfig(representation=compare.representation, orient=compare.orient)
    # the compared model sees the same windows, cropped as it was trained to see them
    cfiles = files if ccfg == cfg else load_files(args.data, ccfg)
    csets = {
        "test_subjects": gather(cfiles, trained_on, 1),
        "held_out_renderer": gather(cfiles, lambda d: d["renderer"] == hr and d["profile"] != hp, None),
        "held_out_profile": gather(cfiles, lambda d: d["renderer"] != hr and d["profile"] == hp, None),
        "held_out_both": gather(cfiles, lambda d: d["renderer"] == hr and d["profile"] == hp, None),
    }
    result = {"arch": arch.label(), "weights": count_weights(model), "representation": args.representation,
              "orient": args.orient, **trained, "hold_renderer": hr, "hold_profile": hp,
              "temperature": temperature, "fg_range": fg, "uncertain_below": args.uncertain_below,
              "data": args.data,
              "compare": compare.path, "model": args.model, "sets": {}}
    for name, (xs, ys) in sets.items():
        if not len(ys):
            continue
        result["sets"][name] = {
            "model": report(predict(model, xs), ys, temperature, fg, xs, args.uncertain_below),
            "compare": report(compare.predict_batch(csets[name][0]), csets[name][1], compare.temperature,
                              compare.fg_range, csets[name][0], args.uncertain_below),
        }
    per_file = {}
    for d, cd in zip(files, cfiles):
        m = d["ok"] & ((d["split"] == 1) if trained_on(d) else True)
        cm = cd["ok"] & ((cd["split"] == 1) if trained_on(cd) else True)
        per_file[Path(d["path"]).name] = {"crops": int(m.sum()),
                                         "model": accuracy(predict(model, d["image"][m]), d["label"][m]),
                                         "compare": accuracy(compare.predict_batch(cd["image"][cm]), cd["label"][cm]),
                                         "held_out": not trained_on(d)}
    result["per_file"] = per_file
    result["seconds"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(result, indent=1)
    print(json.dumps({k: v for k, v in result.items() if k not in ("sets",)}, indent=1))
    for name, r in result["sets"].items():
        print(f"{name:18s} crops {r['model']['crops']:5d}  model {100 * r['model']['accuracy']:.2f} %  "
              f"compare {100 * r['compare']['accuracy']:.2f} %  ECE {r['model'].get('ece_raw', 0):.4f} -> "
              f"{r['model'].get('ece_calibrated', 0):.4f}  abstained {100 * r['model']['abstained']:.1f} % "
              f"(rest {100 * r['model']['accuracy_kept']:.2f} %)")
    if args.json:
        Path(args.json).write_text(text)
    if args.png:
        plot(result, args.png)
    if args.out and not args.model:
        save_weights(model, args.out, args.representation, crop_settings(cfg),
                     {"temperature": repr(temperature), "fg_range": json.dumps(list(fg)),
                      "metrics": {k: v for k, v in result.items() if k != "sets"}}, orient=args.orient)
        print(f"wrote {args.out}")
    return 0


def plot(result: dict, path: str) -> None:
    """Reliability diagram (calibrated) of each held-out set."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot([0.5, 1], [0.5, 1], "k:", lw=1, label="perfect")
    for name, r in result["sets"].items():
        rows = r["model"].get("reliability_calibrated", [])
        if rows:
            m, a, _ = zip(*rows)
            ax.plot(m, a, "o-", label=f"{name} (ECE {r['model']['ece_calibrated']:.3f})")
    ax.set_xlabel("calibrated confidence")
    ax.set_ylabel("accuracy")
    held = f"renderer {result['hold_renderer'] or '-'}, profile {result['hold_profile'] or '-'}"
    ax.set_title(f"held out: {held}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())

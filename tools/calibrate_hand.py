"""Fit a hand model's temperature and training-range check on crop files and write them into its metadata.

    .venv/bin/python tools/calibrate_hand.py --model teleopd/hand/weights/hand_default.safetensors \
        --data data/var_capsule_kinect_v1.npz --eval data/var_*.npz --png docs/results/hand_reliability.png

The temperature minimizes the negative log-likelihood on the test split (people never trained on)
of --data; the foreground range is the [0.5 %, 99.5 %] quantiles of --data's train-split crops.
The tensors are unchanged; the ONNX graph beside the file is exported again. ECE before/after
scaling is printed for every --eval file (all crops of files other than --data, the test split of
--data itself) and drawn as a reliability diagram.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.torch import save_file

from teleopd.config import HandConfig
from teleopd.export import export
from teleopd.hand.classifier import HandClassifier
from teleopd_train.hand import calibration, dataset


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="")
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--eval", nargs="*", default=[])
    ap.add_argument("--out", default="", help="write the calibrated file here (default: --model in place)")
    ap.add_argument("--png", default="")
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    clf = HandClassifier.load(args.model or None)
    cfg = HandConfig(**{**{k: v for k, v in clf.preprocessing.items()}, "representation": clf.representation,
                        "orient": clf.orient})
    fit_p, fit_y, train_x = [], [], []
    for path in args.data:
        d = dataset.load(path, cfg, progress=True)
        test, train = d["ok"] & (d["split"] == 1), d["ok"] & (d["split"] == 0)
        fit_p.append(clf.predict_batch(d["image"][test]))
        fit_y.append(d["label"][test])
        train_x.append(d["image"][train])
    p, y = np.concatenate(fit_p), np.concatenate(fit_y)
    temperature = calibration.fit_temperature(p, y)
    fg = calibration.foreground_range(np.concatenate(train_x))
    result = {"model": clf.path, "fit_on": args.data, "fit_crops": int(len(y)), "temperature": temperature,
              "fg_range": fg, "eval": {}}
    print(f"temperature {temperature:.3f} on {len(y)} crops; foreground range {fg[0]:.4f}..{fg[1]:.4f}")
    for path in args.eval:
        d = dataset.load(path, cfg, progress=True)
        m = d["ok"] & ((d["split"] == 1) if path in args.data else True)
        pe, ye = clf.predict_batch(d["image"][m]), d["label"][m]
        q = calibration.scale(pe, temperature)
        r = {"crops": int(m.sum()), "accuracy": float(((pe >= 0.5) == (ye == 1)).mean()),
             "ece_raw": calibration.ece(pe, ye), "ece_calibrated": calibration.ece(q, ye),
             "reliability_calibrated": calibration.reliability(q, ye)}
        result["eval"][Path(path).name] = r
        print(f"{Path(path).name:38s} {r['crops']:5d} crops  acc {100 * r['accuracy']:.2f} %  "
              f"ECE {r['ece_raw']:.4f} -> {r['ece_calibrated']:.4f}")
    src = Path(clf.path)
    with safe_open(str(src), framework="pt") as f:
        meta = dict(f.metadata() or {})
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    meta.update(temperature=repr(temperature), fg_range=json.dumps(list(fg)),
                calibration=json.dumps({"fit_on": [Path(p).name for p in args.data], "crops": int(len(y))}))
    save_file(tensors, str(args.out or src), metadata=meta)
    # the ONNX graph the daemon runs names the weights file's digest, which the metadata just changed
    print(f"wrote {args.out or src} and {export(args.out or src)}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 5))
        ax.plot([0.5, 1], [0.5, 1], "k:", lw=1, label="perfect calibration")
        for name, r in result["eval"].items():
            mm, aa, _ = zip(*r["reliability_calibrated"])
            label = f"{name.removeprefix('var_').removesuffix('.npz')} (ECE {r['ece_calibrated']:.3f})"
            ax.plot(mm, aa, "o-", ms=3, label=label)
        ax.set_xlabel("calibrated confidence (p_closed_calibrated of the likelier state)")
        ax.set_ylabel("accuracy")
        fitted_on = ", ".join(Path(p).stem for p in args.data)
        ax.set_title(f"shipped model, T = {temperature:.2f} (fitted on {fitted_on} test people)", fontsize=8)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())

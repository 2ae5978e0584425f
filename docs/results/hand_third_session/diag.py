"""Third-session diagnostic: accuracy on training-split subsamples vs held-out, with and without flip averaging.

    .venv/bin/python docs/results/hand_third_session/diag.py [--model data/hand_32f_160160.safetensors]
"""
import argparse, dataclasses, sys
from pathlib import Path
import numpy as np, torch
ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))
torch.set_num_threads(1)
from teleopd.config import HandConfig
from teleopd.hand import dataset
from teleopd.hand.classifier import HandClassifier

ap = argparse.ArgumentParser()
ap.add_argument("--model", default="")
ap.add_argument("--train-sub", type=int, default=2000, help="per training source")
ap.add_argument("--skip-train", action="store_true")
ap.add_argument("--heldout", default="hand20k_v2,hand10k_seed2,hand20k_seed3,hand20k_seed4")
args = ap.parse_args()
clf = HandClassifier.load(args.model or None)
cfg = dataclasses.replace(HandConfig(), representation=clf.representation, **clf.preprocessing)
print("model", clf.config.label(), args.model or "shipped")
rng = np.random.default_rng(0)
res = {}

def acc(p, y):
    return float(((p >= 0.5) == y).mean())

def flip_p(x):
    return 0.5 * (clf.predict_batch(x) + clf.predict_batch(np.ascontiguousarray(x[:, :, ::-1])))

if not args.skip_train:
    tr_all, te_all, clean_tr = [], [], []
    for name in ["hand20k_v2", "hand20k_seed1", "hand10k_seed2", "hand20k_seed3", "hand20k_seed4"]:
        d = dataset.load(f"{ROOT}/data/{name}.npz", cfg)
        tr = np.flatnonzero((d["split"] == 0) & d["ok"])
        sub = rng.choice(tr, min(args.train_sub, len(tr)), replace=False)
        p = clf.predict_batch(d["image"][sub]); y = d["label"][sub]
        half = list(map(str, d["kind_names"])).index("half")
        clean = (d["kind"][sub] != half) & (d["hand_error"][sub] == 0)
        print(f"train split {name}: {len(sub)} crops (of {len(tr)}), accuracy {acc(p, y):.2%}; "
              f"no tracker error, no half: {acc(p[clean], y[clean]):.2%} ({int(clean.sum())})")
        clean_tr.append((p[clean], y[clean]))
        tr_all.append((p, y))
    with np.load(f"{ROOT}/data/hand_pnp_train_v3.npz") as z:
        x = z[f"image_{clf.representation}"].astype(np.float32); y = z["label"]
    sub = rng.choice(len(y), min(args.train_sub, len(y)), replace=False)
    p = clf.predict_batch(x[sub])
    print(f"train pick-and-place v3: {len(sub)} crops (of {len(y)}), accuracy {acc(p, y[sub]):.2%}")
    tr_all.append((p, y[sub]))
    P = np.concatenate([a for a, _ in tr_all]); Y = np.concatenate([b for _, b in tr_all])
    print(f"train subsample pooled: {len(Y)} crops, accuracy {acc(P, Y):.2%}, "
          f"mean cross-entropy {float(-np.mean(np.log(np.clip(np.where(Y == 1, P, 1 - P), 1e-7, 1)))):.4f}")
    P = np.concatenate([a for a, _ in clean_tr]); Y = np.concatenate([b for _, b in clean_tr])
    print(f"train subsample of the crop datasets, no tracker error, no half: {len(Y)} crops, accuracy {acc(P, Y):.2%}")

pooled = {"n": [], "plain": [], "flip": [], "nll": [], "nllf": [], "cn": [], "cp": []}
for name in args.heldout.split(","):
    d = dataset.load(f"{ROOT}/data/{name}.npz", cfg)
    m = (d["split"] == 1) & d["ok"]
    x, y = d["image"][m], d["label"][m]
    p = clf.predict_batch(x); pf = flip_p(x)
    a, af = acc(p, y), acc(pf, y)
    nll = -np.log(np.clip(np.where(y == 1, p, 1 - p), 1e-7, 1))
    half = list(map(str, d["kind_names"])).index("half")
    clean = (d["kind"][m] != half) & (d["hand_error"][m] == 0)
    print(f"held-out {name}: {len(y)} crops, plain {a:.2%}, flip-averaged {af:.2%} ({100 * (af - a):+.2f} pt), "
          f"mean cross-entropy {nll.mean():.4f}; no tracker error, no half: plain {acc(p[clean], y[clean]):.2%} "
          f"flip {acc(pf[clean], y[clean]):.2%} ({int(clean.sum())})")
    pooled["cn"].append(int(clean.sum())); pooled["cp"].append(((p[clean] >= .5) == y[clean]).sum())
    pooled["n"].append(len(y)); pooled["plain"].append(((p >= .5) == y).sum()); pooled["flip"].append(((pf >= .5) == y).sum())
    pooled["nll"].append(nll.sum())
n = sum(pooled["n"])
print(f"held-out pooled: {n} crops, plain {sum(pooled['plain']) / n:.2%}, flip-averaged {sum(pooled['flip']) / n:.2%} "
      f"({100 * (sum(pooled['flip']) - sum(pooled['plain'])) / n:+.2f} pt), mean cross-entropy {sum(pooled['nll']) / n:.4f}")
print(f"held-out pooled, no tracker error, no half: {sum(pooled['cn'])} crops, plain {sum(pooled['cp']) / sum(pooled['cn']):.2%}")

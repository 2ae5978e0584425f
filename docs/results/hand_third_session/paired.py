"""Third-session diagnostic: shipped vs data/hand_32f_160160.safetensors (or argv[1]) on the same held-out crops (exact McNemar).

    .venv/bin/python docs/results/hand_third_session/paired.py [other.safetensors]
"""
import dataclasses, sys, math
from pathlib import Path
import numpy as np, torch
ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT)); torch.set_num_threads(1)
from teleopd.config import HandConfig
from teleopd.hand import dataset
from teleopd.hand.classifier import HandClassifier
a = HandClassifier.load(None); b = HandClassifier.load(sys.argv[1] if len(sys.argv) > 1 else f"{ROOT}/data/hand_32f_160160.safetensors")
assert a.preprocessing == b.preprocessing and a.representation == b.representation
cfg = dataclasses.replace(HandConfig(), representation=a.representation, **a.preprocessing)
def binom_two_sided(k, n):
    # exact McNemar: two-sided binomial p for k of n discordant at p = 0.5
    pk = sum(math.comb(n, i) for i in range(0, min(k, n - k) + 1)) / 2 ** n
    return min(1.0, 2 * pk)
groups = {"seeds 0/2/3/4": ["hand20k_v2", "hand10k_seed2", "hand20k_seed3", "hand20k_seed4"], "seeds 5/6": ["hand20k_seed5", "hand20k_seed6"]}
for g, names in groups.items():
    ca, cb, cbf = [], [], []
    for name in names:
        d = dataset.load(f"{ROOT}/data/{name}.npz", cfg)
        m = (d["split"] == 1) & d["ok"]; x, y = d["image"][m], d["label"][m]
        ca.append((a.predict_batch(x) >= .5) == y); cb.append((b.predict_batch(x) >= .5) == y)
        xf = np.ascontiguousarray(x[:, :, ::-1])
        cbf.append((0.5 * (b.predict_batch(x) + b.predict_batch(xf)) >= .5) == y)
    ca, cb, cbf = map(np.concatenate, (ca, cb, cbf))
    n01 = int((ca & ~cb).sum()); n10 = int((~ca & cb).sum())
    print(f"{g}: {len(ca)} crops; shipped {ca.mean():.2%}, {Path(b.path).stem} {cb.mean():.2%} ({100 * (cb.mean() - ca.mean()):+.2f} pt), "
          f"it flip-averaged {cbf.mean():.2%}; only shipped right {n01}, only it right {n10}, "
          f"exact McNemar p = {binom_two_sided(min(n01, n10), n01 + n10):.3f}")

"""Third-session diagnostic: single-frame CNN cost, plain (HandClassifier.predict) vs flip-averaged (batch of 2, one forward).

    .venv/bin/python docs/results/hand_third_session/flipcost.py "" data/hand_32f_160160.safetensors
"""
import copy, sys, time, warnings
from pathlib import Path
import numpy as np, torch
ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))
torch.set_num_threads(1)
from teleopd.hand.classifier import HandClassifier, _MaxPool2x2
from teleopd.hand.crop import SIDE

def fast2(model):
    fast = copy.deepcopy(model).eval()
    for i, layer in enumerate(fast.layers):
        if isinstance(layer, torch.nn.MaxPool2d):
            fast.layers[i] = _MaxPool2x2()
    with torch.inference_mode(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.freeze(torch.jit.trace(fast, torch.zeros(2, 1, SIDE, SIDE)))

models = sys.argv[1:] or [""]
clfs = [(m or "shipped", HandClassifier.load(m or None)) for m in models]
f2s = [fast2(c.model) for _, c in clfs]
rng = np.random.default_rng(0)
imgs = [rng.random((SIDE, SIDE), dtype=np.float32) for _ in range(16)]

@torch.inference_mode()
def predict_flip(f2, image):
    x = torch.from_numpy(np.ascontiguousarray(image, dtype=np.float32)).view(1, 1, SIDE, SIDE)
    x = torch.cat([x, x.flip(-1)])
    p = torch.softmax(f2(x), 1)[:, 1]
    return float(p.mean())

# check equivalence
for (name, c), f2 in zip(clfs, f2s):
    a = [0.5 * (c.predict(im) + c.predict(np.ascontiguousarray(im[:, ::-1]))) for im in imgs]
    b = [predict_flip(f2, im) for im in imgs]
    print(name, "max |flip path - two predicts|", max(abs(u - v) for u, v in zip(a, b)))
N = 3000
t = {f"{n} {k}": [] for n, _ in clfs for k in ("plain", "flip")}
for k in range(N + 200):
    im = imgs[k % len(imgs)]
    for (name, c), f2 in zip(clfs, f2s):
        c0 = time.thread_time(); c.predict(im); c1 = time.thread_time(); predict_flip(f2, im); c2 = time.thread_time()
        if k >= 200:
            t[f"{name} plain"].append(c1 - c0); t[f"{name} flip"].append(c2 - c1)
import os
print("load average", os.getloadavg())
for k, v in t.items():
    a = np.asarray(v) * 1e3
    print(f"{k}: median {np.median(a):.3f} ms, p95 {np.percentile(a, 95):.3f} ms, mean {a.mean():.3f} ms")

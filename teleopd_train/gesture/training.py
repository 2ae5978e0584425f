"""Training and offline scoring of the MCCNN on motion-image windows (used by tools/, not the daemon)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from teleopd.gesture import model as gm


@dataclass
class TrainResult:
    """A trained model and what it cost."""

    model: gm.MCCNN
    seconds: float
    losses: list[float]


def train(
    images: np.ndarray,
    labels: np.ndarray,
    *,
    epochs: int = 20,
    lr: float = 0.01,
    momentum: float = 0.9,
    batch: int = 16,
    seed: int = 0,
    shift: int = 4,
    cosine: bool = False,
    jitter: Jitter | None = None,
    mirror: float = 0.0,
    init: gm.MCCNN | None = None,
    on_epoch=None,
    progress: bool = True,
) -> TrainResult:
    """SGD on cross-entropy of the logistic-regression output (paper 2: learning rate 0.01).

    jitter: random scale/rotation/gain per image on top of the ±shift px shift (None: shift only).
    mirror: share of each batch flipped left-right with point_left and point_right swapped (left-handed users).
    init: start from this model's weights (fine-tuning; its calibration temperature is reset to 1).
    on_epoch(epoch, model): called after each epoch (e.g. to score a validation set).
    """
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = gm.MCCNN()
    if init is not None:
        model.load_state_dict(init.state_dict())
    opt = torch.optim.SGD(model.parameters(), lr=lr, momentum=momentum)
    x = gm.to_input(images)
    y = torch.from_numpy(np.asarray(labels, dtype=np.int64))
    losses: list[float] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=epochs * len(x), unit="win", desc=f"train seed {seed}", leave=False)
    t0 = time.perf_counter()
    model.train()
    for epoch in range(epochs):
        if cosine:  # anneal the learning rate to 0 over the epochs: steadier ends across seeds
            for g in opt.param_groups:
                g["lr"] = lr * 0.5 * (1 + np.cos(np.pi * epoch / epochs))
        order = rng.permutation(len(x))
        total = 0.0
        for i in range(0, len(x), batch):
            idx = torch.from_numpy(order[i:i + batch])
            xb = _jittered(x[idx], shift, jitter, rng) if jitter else _shifted(x[idx], shift, rng)
            yb = y[idx]
            if mirror > 0:
                xb, yb = mirrored(xb, yb, rng.random(len(idx)) < mirror)
            loss = F.cross_entropy(model(xb), yb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
            if bar is not None:
                bar.update(len(idx))
        losses.append(total / len(x))
        if bar is not None:
            bar.set_postfix(loss=f"{losses[-1]:.3f}")
        if on_epoch is not None:
            model.eval()
            on_epoch(epoch, model)
            model.train()
    if bar is not None:
        bar.close()
    model.eval()
    return TrainResult(model, time.perf_counter() - t0, losses)


@dataclass(frozen=True)
class Jitter:
    """Augmentation ranges beyond the shift: the same gesture by another body, stance and speed."""

    scale: float = 0.1  # ± relative size: box from a mis-estimated torso length, taller/shorter arms
    rotate_deg: float = 5.0  # ± in-plane rotation: a leaning body, camera roll
    gain: float = 0.2  # ± relative intensity: faster/slower or nearer/farther motion sums brighter/darker


def _jittered(x: torch.Tensor, shift: int, jitter: Jitter, rng: np.random.Generator) -> torch.Tensor:
    """Each image shifted by ±shift px, scaled, rotated about the centre (zero fill) and gain-scaled."""
    b, _, h, w = x.shape
    s = 1.0 + rng.uniform(-jitter.scale, jitter.scale, b)
    a = np.deg2rad(rng.uniform(-jitter.rotate_deg, jitter.rotate_deg, b))
    t = rng.uniform(-shift, shift, (b, 2)) * 2.0 / np.array([w, h])  # pixels → normalized [-1, 1]
    # affine_grid maps output → input coordinates: the inverse of "scale by s, rotate by a".
    theta = np.zeros((b, 2, 3))
    theta[:, 0, 0], theta[:, 0, 1] = np.cos(a) / s, -np.sin(a) / s
    theta[:, 1, 0], theta[:, 1, 1] = np.sin(a) / s, np.cos(a) / s
    theta[:, :, 2] = t
    grid = F.affine_grid(torch.from_numpy(theta).float(), list(x.shape), align_corners=False)
    out = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    g = torch.from_numpy(1.0 + rng.uniform(-jitter.gain, jitter.gain, (b, 1, 1, 1))).float()
    return (out * g).clamp_(0.0, 1.0)


# A left-handed user's gesture is the right-handed one seen in a mirror: pointing to the user's left or
# right keeps its side in the image (the arm crosses the body or not), so the labels swap with the flip.
MIRROR_LABELS = {"point_left": "point_right", "point_right": "point_left"}


def mirrored(x: torch.Tensor, y: torch.Tensor, which: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Images x (B, C, H, W) with the rows in `which` flipped left-right and their labels mirrored."""
    if not which.any():
        return x, y
    swap = torch.arange(len(gm.CLASSES))
    for a, b in MIRROR_LABELS.items():
        swap[gm.CLASSES.index(a)] = gm.CLASSES.index(b)
    m = torch.from_numpy(which)
    x = x.clone()
    x[m] = x[m].flip(-1)
    return x, torch.where(m, swap[y], y)


def _shifted(x: torch.Tensor, shift: int, rng: np.random.Generator) -> torch.Tensor:
    """Each image moved by up to ±shift pixels (zero fill): the skeleton's box is never exact."""
    if shift <= 0:
        return x
    b, _, h, w = x.shape
    padded = F.pad(x, (shift, shift, shift, shift))
    offs = rng.integers(0, 2 * shift + 1, size=(b, 2))
    return torch.stack([padded[i, :, dy:dy + h, dx:dx + w] for i, (dy, dx) in enumerate(offs)])


def confusion(model: gm.MCCNN, images: np.ndarray, labels: np.ndarray, batch: int = 64) -> np.ndarray:
    """Confusion matrix (true × predicted) counts."""
    n = len(model.classes)
    cm = np.zeros((n, n), dtype=np.int64)
    for i in range(0, len(images), batch):
        pred = gm.predict_proba(model, images[i:i + batch]).argmax(1)
        np.add.at(cm, (np.asarray(labels[i:i + batch]), pred), 1)
    return cm


def f_scores(cm: np.ndarray) -> np.ndarray:
    """Per-class F1 from a confusion matrix (0 where a class is never true nor predicted)."""
    tp = np.diag(cm).astype(np.float64)
    precision = tp / np.maximum(cm.sum(0), 1)
    recall = tp / np.maximum(cm.sum(1), 1)
    return np.where(precision + recall > 0, 2 * precision * recall / np.maximum(precision + recall, 1e-12), 0.0)


def stream_windows(
    depths, intrinsics, skeletons, t: int, every: int = 1, min_fill: float = 0.8,
) -> tuple[np.ndarray, np.ndarray]:
    """Motion images of the sliding window after each frame of a stream, as the recognizer sees them.

    Returns (images uint8 (K, 100, 100), index of the window's last frame (K,)); windows less than
    min_fill full (stream start, after a body loss) are skipped like the recognizer skips them.
    """
    from teleopd.gesture.motion import MotionImager

    imager = MotionImager(t)
    images, ends = [], []
    for i, (depth, joints) in enumerate(zip(depths, skeletons, strict=True)):
        if imager.push(depth, intrinsics, joints) and imager.filled >= max(1, int(min_fill * t)) and i % every == 0:
            images.append(imager.image())
            ends.append(i)
    if not images:
        return np.zeros((0, 100, 100), np.uint8), np.zeros(0, np.int64)
    return np.stack(images), np.asarray(ends, dtype=np.int64)


def coverage(start: int, end: int, window_end: int, t: int) -> float:
    """How much of a gesture [start, end] (frames) the window of t differences ending at window_end holds.

    1 when the window holds the whole gesture, or is entirely filled with it when the gesture is
    longer than the window (a slow turn_around never fits a 2 s window).
    """
    lo = window_end - t  # the window spans frames lo..window_end
    inside = max(0, min(end, window_end) - max(start, lo) + 1)
    return inside / max(1, min(end - start + 1, t))

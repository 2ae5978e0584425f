"""Training and evaluation of HandNet on crop datasets: cross-subject, seeded, CPU."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from teleopd.hand.model import HandNet, HandNetConfig


@dataclass(frozen=True)
class TrainBudget:
    """How much a run may spend (the grid uses a reduced one)."""

    epochs: int = 4
    batch: int = 64
    lr: float = 1e-3
    max_train: int = 0  # 0 = every training sample
    seed: int = 0
    augment: bool = True  # random flips / 1-2 px shifts: cheap, helps cross-subject
    distill_weight: float = 0.5  # share of the loss on a teacher's soft labels, when one is given
    distill_temperature: float = 2.0


def seed_everything(seed: int) -> None:
    """Fixed seeds for Python, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def subject_split(subjects: np.ndarray, test_subjects: int | list[int], seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Boolean train/test masks holding out whole subjects (cross-person)."""
    ids = np.unique(subjects)
    if isinstance(test_subjects, int):
        held = np.random.default_rng(seed).choice(ids, size=test_subjects, replace=False)
    else:
        held = np.asarray(test_subjects)
    test = np.isin(subjects, held)
    return ~test, test


def _augment(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    # Horizontal flips make a right hand look like a left one (both are served); small shifts
    # stand in for the 1-3 cm skeleton jitter that moves the crop centre.
    flip = torch.rand(x.shape[0], generator=gen) < 0.5
    x = torch.where(flip[:, None, None, None], x.flip(-1), x)
    dx, dy = (int(v) for v in torch.randint(-2, 3, (2,), generator=gen))
    return torch.roll(x, shifts=(dy, dx), dims=(-2, -1))


@torch.no_grad()
def _soft_labels(teacher: torch.nn.Module, x: torch.Tensor, temperature: float, batch: int = 512) -> torch.Tensor:
    # Flip-averaged (the teacher's best figure) and so unchanged by the flip augmentation; computed once,
    # on the unshifted crops, which keeps a distilled run as cheap as a plain one.
    teacher.eval()
    out = [0.5 * (torch.softmax(teacher(xb) / temperature, 1) + torch.softmax(teacher(xb.flip(-1)) / temperature, 1))
           for xb in x.split(batch)]
    return torch.cat(out) if out else torch.zeros(0, 2)


def train_model(config: HandNetConfig | torch.nn.Module, images: np.ndarray, labels: np.ndarray,
                budget: TrainBudget = TrainBudget(), progress: bool = True, desc: str = "train",
                init: HandNet | None = None, teacher: torch.nn.Module | None = None) -> torch.nn.Module:
    """Adam + cross-entropy on (N, 50, 50) float32 images with 0/1 labels, optionally distilled from `teacher`.

    `config` is a HandNet's, or any module from (N, 1, 50, 50) to class logits (diagnostic probes).
    """
    seed_everything(budget.seed)
    gen = torch.Generator().manual_seed(budget.seed)
    if budget.max_train and len(images) > budget.max_train:
        keep = np.random.default_rng(budget.seed).choice(len(images), budget.max_train, replace=False)
        images, labels = images[keep], labels[keep]
    x = torch.from_numpy(np.ascontiguousarray(images, np.float32)).unsqueeze(1)
    y = torch.from_numpy(np.asarray(labels, np.int64))
    model = HandNet(config) if isinstance(config, HandNetConfig) else config
    if init is not None:
        model.load_state_dict(init.state_dict())
    opt = torch.optim.Adam(model.parameters(), lr=budget.lr)
    steps = budget.epochs * math.ceil(len(x) / budget.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=budget.lr, total_steps=max(steps, 1))
    bar = tqdm(total=steps, desc=desc, disable=not progress, leave=False, unit="step")
    temp = budget.distill_temperature
    soft = _soft_labels(teacher, x, temp) if teacher is not None else None
    model.train()
    for _ in range(budget.epochs):
        order = torch.randperm(len(x), generator=gen)
        for i in range(0, len(x), budget.batch):
            idx = order[i: i + budget.batch]
            xb = _augment(x[idx], gen) if budget.augment else x[idx]
            logits = model(xb)
            loss = F.cross_entropy(logits, y[idx])
            if soft is not None:  # Hinton et al. 2015: T^2 keeps the soft term's gradient scale
                kl = F.kl_div(F.log_softmax(logits / temp, 1), soft[idx], reduction="batchmean")
                loss = (1 - budget.distill_weight) * loss + budget.distill_weight * temp ** 2 * kl
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            bar.update()
            bar.set_postfix(loss=f"{loss.item():.3f}", refresh=False)
    bar.close()
    return model.eval()


@torch.inference_mode()
def predict(model: torch.nn.Module, images: np.ndarray, batch: int = 512) -> np.ndarray:
    """p_closed of (N, 50, 50) images."""
    model.eval()
    x = torch.from_numpy(np.ascontiguousarray(images, np.float32)).unsqueeze(1)
    out = [torch.softmax(model(x[i: i + batch]), 1)[:, 1] for i in range(0, len(x), batch)]
    return torch.cat(out).numpy() if out else np.zeros(0, np.float32)


def accuracy(p_closed: np.ndarray, labels: np.ndarray) -> float:
    """Share of argmax predictions equal to the 0/1 labels."""
    return float(((p_closed >= 0.5).astype(np.int64) == np.asarray(labels)).mean()) if len(labels) else float("nan")

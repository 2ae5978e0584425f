"""Train the gesture MCCNN (paper 2) on simulated streams, split by subject; report and ship.

    # 1. render motion-image windows of each subject's stream (cached, deterministic by seed)
    .venv/bin/python tools/train_gesture.py render --subjects 0-47 --per-class 4
    # 2. train + evaluate cross-subject, one run per call; then summarize, write figures, ship run 0
    #    (the shipped model's commands; docs/results/gesture.md has the figures)
    .venv/bin/python tools/train_gesture.py fit --subjects 0-47 --test-subjects 7,8,9 --per-class 4 \
        --epochs 6 --memory 30 --cosine --scale 0.1 --rotate 5 --gain 0.2 --run-index 0   # and 1
    .venv/bin/python tools/train_gesture.py merge --runs 0,1      # add --ship only after the tests and online eval
    # choices are made on --val-subjects (training subjects held out, scored every epoch), never the test ones

Frames are used at 15 fps (every 2nd of 30). Windows are taken every 2 used frames along each
continuous stream, exactly as the online recognizer sees them. A window is a gesture example when it
ends between 0.2 s before and 0.53 s after its gesture's end (-3..+8 used frames at 15 fps) and holds
≥ 70% of it (or is ≥ 70% filled with it, for gestures longer than the window), a "stand" example when
it holds ≤ 10% of any gesture; windows in between are left out.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from teleopd.gesture import model as gm
from teleopd_train.gesture.training import Jitter, confusion, coverage, f_scores, train

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "data" / "gesture"
STEP = 2  # the motion representation samples 15 Hz of the 30 fps stream (GestureConfig.sample_hz)
MEMORIES = (23, 30, 45)  # memory sizes t stored per window, in used frames (1.5, 2, 3 s)
STRIDE = 2  # a window every STRIDE used frames
VERSION = "_v2"  # stream plan version in the cache names
SEED = 20260613


def _ids(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


# Variety across people (--variety): every other subject performs back-to-back (0.3–1.0 s between commands
# instead of 1.0–3.0 s), and pairs of subjects cycle through the sensor profiles (two of four on Kinect v1).
VARIETY_GAPS = ((1.0, 3.0), (0.3, 1.0))
VARIETY_PROFILES = ("kinect_v1", "kinect_v1", "realsense_d435", "azure_kinect_nfov")


def recipe(subject: int, variety: bool) -> tuple[tuple[float, float], str]:
    """(gaps between gestures in s, sensor profile) of a training subject's stream."""
    if not variety:
        return VARIETY_GAPS[0], VARIETY_PROFILES[0]
    return VARIETY_GAPS[subject % 2], VARIETY_PROFILES[(subject // 2) % len(VARIETY_PROFILES)]


def subject_cache(subject: int, per_class: int, variety: bool = False, seed: int = SEED) -> Path:
    """Cache file of one subject's windows."""
    if not variety:
        return CACHE / f"subject{subject:03d}_s{seed}_n{per_class}_k{STEP}{VERSION}.npz"
    (lo, hi), name = recipe(subject, variety)
    return CACHE / f"subject{subject:03d}_s{seed}_n{per_class}_k{STEP}_g{lo:g}-{hi:g}_{name}_v3.npz"


def render_subject(subject: int, per_class: int, seed: int = SEED, variety: bool = False) -> Path:
    """Render one subject's stream and store its windows (all memory sizes) and segments."""
    from tqdm import tqdm

    from teleopd.gesture.motion import MotionImager, body_box
    from teleopd.sim.profiles import profile
    from teleopd.sim.streams import COMMANDS, FPS, plan_stream, render_stream

    out = subject_cache(subject, per_class, variety, seed)
    if out.exists():
        return out
    gaps, sensor_name = recipe(subject, variety)
    plan = plan_stream(seed, subject, per_class * len(COMMANDS), idle_s=gaps)
    sensor = profile(sensor_name)
    imager = MotionImager(max(MEMORIES))
    images = {t: [] for t in MEMORIES}
    ends: list[int] = []
    n = int(np.ceil(plan.duration_s * FPS))
    frames = render_stream(plan, seed, sensor, box_of=body_box, step=STEP)
    bar = tqdm(frames, total=len(range(0, n, STEP)), desc=f"subject {subject}", unit="fr", mininterval=10)
    for k, f in enumerate(bar):
        ok = imager.push(f.depth, sensor.intrinsics, f.joints)
        if ok and k % STRIDE == 0 and imager.filled >= min(MEMORIES):
            for t in MEMORIES:
                images[t].append(imager.image(t))
            ends.append(k)
    # segments in used-frame indices (frame index // STEP), like `ends`
    segs = np.array([(round(s * FPS / STEP), round(e * FPS / STEP), gm.CLASSES.index(lab))
                     for lab, s, e in plan.segments()])
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        out, ends=np.asarray(ends), segments=segs, subject=subject, frames=n,
        **{f"images_{t}": np.stack(images[t]) for t in MEMORIES},
    )
    return out


TELEOP_SCENARIOS = ("pick_and_place", "two_people")  # reaching and grasping: the teleoperation itself


def teleop_cache(scenario: str, seed: int, variety: bool = False) -> Path:
    """Cache file of one teleoperation scene's windows."""
    if not variety:
        return CACHE / f"teleop_{scenario}_s{seed}_k{STEP}.npz"
    return CACHE / f"teleop_{scenario}_s{seed}_k{STEP}_{recipe(seed, variety)[1]}_v3.npz"


def render_teleop(scenario: str, seed: int, variety: bool = False) -> Path:
    """Windows of a teleoperation scenario (no command performed), as the daemon's recognizer sees them.

    variety: the scene is seen by the sensor profile a subject of this number would get (recipe).
    """
    from teleopd.gesture.motion import MotionImager
    from teleopd.safety import select_body
    from teleopd.sim.profiles import profile
    from teleopd.sim.scenarios import play

    out = teleop_cache(scenario, seed, variety)
    if out.exists():
        return out
    sensor = profile(recipe(seed, variety)[1])
    imager = MotionImager(max(MEMORIES))
    images = {t: [] for t in MEMORIES}
    engaged, used = None, 0
    # Only the frames a 15 Hz recognizer samples are rendered (every STEP-th of 30 fps).
    for frame, _, step in play(scenario, seed, sensor, every=STEP):
        body = select_body(iter(frame.bodies), engaged) if not step.skip else None
        if body != engaged:
            imager.reset()  # the daemon restarts the window for a new user
            engaged, used = body, 0
        if body is None:
            continue
        joints = next(b["joints"] for b in frame.bodies if b["body_id"] == body)
        if not imager.push(frame.depth, sensor.intrinsics, joints):
            continue
        used += 1
        # From the fill the recognizer starts judging at (80 %): those first windows are judged too.
        for t in MEMORIES:
            if used % STRIDE == 0 and imager.filled >= int(0.8 * t):
                images[t].append(imager.image(t))
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **{f"images_{t}": np.asarray(images[t], np.uint8).reshape(-1, gm.SIZE, gm.SIZE)
                                for t in MEMORIES})
    return out


def load_teleop(seeds: list[int], t: int, variety: bool = False) -> np.ndarray:
    """Cached teleoperation windows (memory t) of TELEOP_SCENARIOS at these scenario seeds."""
    parts = []
    for scenario in TELEOP_SCENARIOS:
        for seed in seeds:
            with np.load(teleop_cache(scenario, seed, variety)) as d:
                parts.append(d[f"images_{t}"])
    return np.concatenate(parts)


def label_windows(data, t: int, partial: bool = False):
    """(images, labels, keep mask, early mask) of one subject's windows for memory size t (module doc).

    partial: also keep the windows of a gesture's first half (coverage 0.1–0.5, ending before the
    gesture's example windows) labelled stand, "no command yet"; the early mask marks them (all
    False without partial).
    """
    ends, segs = data["ends"], data["segments"]
    images = data[f"images_{t}"]
    labels = np.full(len(ends), gm.CLASSES.index("stand"))
    keep = np.zeros(len(ends), bool)
    early = np.zeros(len(ends), bool)
    for i, e in enumerate(ends):
        if e < t:  # the window is not full yet
            continue
        covs = [coverage(int(s), int(g_end), int(e), t) for s, g_end, _ in segs]
        best = int(np.argmax(covs)) if covs else -1
        if best < 0 or covs[best] <= 0.1:
            keep[i] = True
        else:
            s, g_end, lab = segs[best]
            if covs[best] >= 0.7 and -3 <= e - g_end <= 8:
                labels[i], keep[i] = lab, True
            elif partial and covs[best] <= 0.5 and e - g_end < -3:
                keep[i] = early[i] = True
    return images[keep], labels[keep], keep, early[keep]


def load_subjects(ids: list[int], t: int, per_class: int, seed: int = SEED, partial: bool = False,
                  variety: bool = False):
    """Windows of the given subjects: (images, labels, subject ids, early-partial mask)."""
    xs, ys, ss, es = [], [], [], []
    for sid in ids:
        with np.load(subject_cache(sid, per_class, variety, seed)) as d:
            x, y, _, early = label_windows(d, t, partial)
        xs.append(x)
        ys.append(y)
        ss.append(np.full(len(y), sid))
        es.append(early)
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ss), np.concatenate(es)


def balance_stand(x, y, rng, ratio: float = 1.5, early=None, early_share: float = 0.0):
    """Keep at most ratio × (mean gesture-class count) stand windows: idle dominates a stream.

    With early (mask of early-partial or teleoperation windows labelled stand), up to early_share of that budget is
    filled with them, the rest with idle windows: the same number of windows, the same training time.
    """
    stand = gm.CLASSES.index("stand")
    counts = np.bincount(y, minlength=len(gm.CLASSES))
    cap = int(ratio * counts[np.arange(len(counts)) != stand].mean())
    if early is None:
        idx = np.flatnonzero(y == stand)
        drop = rng.permutation(idx)[cap:] if len(idx) > cap else np.zeros(0, np.int64)
    else:
        part = rng.permutation(np.flatnonzero(early))
        idle = rng.permutation(np.flatnonzero((y == stand) & ~early))
        n_part = min(len(part), int(early_share * cap))
        drop = np.concatenate([part[n_part:], idle[cap - n_part:]])
    keep = np.setdiff1d(np.arange(len(y)), drop)
    return x[keep], y[keep]


def plot(cm: np.ndarray, f_mean: np.ndarray, f_std: np.ndarray, out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(gm.CLASSES)
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.bar(names, 100 * f_mean, yerr=100 * f_std, capsize=4, color="#4C72B0")
    ax.set_ylim(max(0, 100 * (f_mean - f_std).min() - 5), 100.5)
    ax.set_ylabel("F-score (%)")
    ax.set_title("Per-class F-score, held-out subjects (Fig. 6 analog)")
    for i, v in enumerate(f_mean):
        ax.text(i, 100 * v + 0.3, f"{100 * v:.1f}", ha="center", va="bottom", fontsize=8)
    plt.xticks(rotation=20)
    fig.tight_layout()
    fig.savefig(out_dir / "gesture_fscore.png", dpi=120)
    plt.close(fig)
    norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(5.6, 4.8))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(names)), names, rotation=35, ha="right")
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    for i in range(len(names)):
        for j in range(len(names)):
            ax.text(j, i, f"{norm[i, j]:.2f}\n({cm[i, j]})", ha="center", va="center", fontsize=7,
                    color="white" if norm[i, j] > 0.5 else "black")
    ax.set_title("Confusion, held-out subjects, all runs (Fig. 7 analog)")
    fig.tight_layout()
    fig.savefig(out_dir / "gesture_confusion.png", dpi=120)
    plt.close(fig)


def recognition_time(model: gm.MCCNN, x: np.ndarray, n: int = 200) -> tuple[float, float]:
    """Mean and std (s) of classifying one window (batch of 1), after warm-up."""
    inp = gm.to_input(x[:1])
    times = []
    with torch.inference_mode():
        for i in range(n + 10):
            t0 = time.perf_counter()
            model(inp)
            if i >= 10:
                times.append(time.perf_counter() - t0)
    return float(np.mean(times)), float(np.std(times))


def _augmentation(jitter: dict | None) -> str:
    """The training augmentation in words."""
    if not jitter:
        return "±4 px shift augmentation"
    return (f"augmentation: ±{jitter['shift_px']} px shift, ±{100 * jitter['scale']:.0f}% scale, "
            f"±{jitter['rotate_deg']:g}° rotation, ±{100 * jitter['gain']:.0f}% intensity gain")


def _early(share: float | None) -> str:
    """The early-partial stand windows in words (empty when not used)."""
    if not share:
        return ""
    return (f"; {100 * share:.0f}% of the stand budget are windows holding a gesture's first half "
            f"(coverage 0.1–0.5, before its example windows), labelled stand")


def _sensors(summary: dict) -> str:
    """The sensor profiles of the training streams in words."""
    return "Kinect v1, RealSense D435 and Azure Kinect NFOV" if summary.get("variety") else "Kinect v1"


def _variety(summary: dict) -> str:
    """The variety recipe, teleoperation negatives, mirroring and fine-tuning in words (empty when not used)."""
    out = ""
    if summary.get("variety"):
        out += ("; every other subject back-to-back (0.3–1.0 s between commands, else 1.0–3.0 s), pairs of "
                "subjects cycling Kinect v1, Kinect v1, RealSense D435, Azure Kinect NFOV (`recipe`)")
    if summary.get("teleop_share"):
        out += (f"; {100 * summary['teleop_share']:.0f}% of the stand budget ({summary.get('stand_ratio', 1.5):g}× the "
                f"mean gesture-class count) are teleoperation windows (pick_and_place, two_people, seeds "
                f"{summary.get('teleop_seeds')}), labelled stand")
    if summary.get("mirror"):
        out += (f"; {100 * summary['mirror']:.0f}% of each batch mirrored with point_left/point_right swapped "
                "(left-handed users)")
    if summary.get("init"):
        out += f"; fine-tuned from {Path(summary['init']).name} (the file of that name before this fit)"
    return out


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _spread(summary: dict) -> str:
    """The macro F over several runs in words (empty for one run)."""
    if summary["runs"] < 2:
        return "One run."
    return (f"Over {summary['runs']} runs (seeds {SEED}..{SEED + summary['runs'] - 1}, same split): macro F "
            f"{100 * summary['macro_f_mean']:.2f} ± {100 * summary['macro_f_std']:.2f}%.")


def _id_ranges(ids: list[int]) -> str:
    """Subject ids as ranges: 0-6, 10-47, 2000-2210."""
    parts: list[list[int]] = []
    for i in sorted(ids):
        if parts and i == parts[-1][1] + 1:
            parts[-1][1] = i
        else:
            parts.append([i, i])
    return ", ".join(f"{a}" if a == b else f"{a}–{b}" for a, b in parts)


OTHER_WEIGHTS = "# Alternative: "  # the card's sections on the other shipped weights, kept as they are


def write_card(summary: dict, run0: dict, command: str) -> None:
    """weights/MODEL_CARD.md from the numbers of this very fit (its sections on other weights kept)."""
    f0 = run0["f"]
    rows = "\n".join(f"| {c} | {100 * v:.1f} |" for c, v in zip(gm.CLASSES, f0))
    text = f"""# Gesture model card: `mccnn.safetensors`

**What**: paper 2's multi-channel CNN (teleopd.gesture.model.MCCNN: motion image, Sobel-x, Sobel-y
channels; per channel conv 20×5×5 → max-pool 5 → tanh → conv 50×4×4 → max-pool 5 → tanh, 3×3 maps;
hidden 500 tanh; logistic regression over {", ".join(gm.CLASSES)}). Input: one 100×100 uint8 motion
image (teleopd.gesture.motion, memory t = {summary["memory"]} frames at 15 fps = {summary["memory"] / 15:.1f} s).
The architecture is stored in the file's metadata and checked at load (`ArchitectureError`).

**Trained on**: simulated depth streams only (teleopd.sim: ray-cast {_sensors(summary)} with their noise and
skeleton-tracker error models; gestures of teleopd/sim/gestures.py, right hand, 0.6–1.6× speed,
0.7–1.3× amplitude), {len(summary["train_subjects"])} subjects {_id_ranges(summary["train_subjects"])} (seeded identities of
teleopd.sim.streams.plan_stream, seed {SEED}). Windows: see tools/train_gesture.py{_early(summary.get("early_stand"))}{_variety(summary)}.
SGD, learning rate {summary["lr"]}{" cosine-annealed to 0" if summary.get("cosine") and summary["epochs"] > 1 else ""}, momentum {summary["momentum"]}, batch 16, {_plural(summary["epochs"], "epoch")},
{_augmentation(summary.get("jitter"))}, torch seed {run0["seed"]}, CPU, {_plural(summary.get("threads") or 1, "thread")}; {run0["train_s"] / 60:.1f} min.

**Held-out subjects** {summary["test_subjects"]} (never seen in training), this model (run 0):
macro F {100 * run0["macro_f"]:.2f}%.

| class | F (%) |
|---|---|
{rows}

{_spread(summary)}

**Reproduce**: `{command}` (after `tools/train_gesture.py render`, see its docstring).

**Online** (continuous streams through GestureRecognizer, Levenshtein accuracy, false triggers,
delay) and how the recipe was chosen (validation on training subjects, never the held-out ones):
docs/results/gesture.md.

**Limits**: synthetic people and sensors only; right-handed performances{" (left-handed ones only as mirrored windows)" if summary.get("mirror") else ""}; users roughly facing the
sensor (yaw within ±34°) at 1.6–3.5 m; one user in the crop. Real Kinect data, left-handed users or
other gesture styles are untested. A misrecognition can only pause/resume/toggle mode (never move
the arm), see the daemon's gesture actions.
"""  # noqa: E501 (a line here is a line of the model card)
    card = gm.SHIPPED.parent / "MODEL_CARD.md"
    others = card.read_text().partition(OTHER_WEIGHTS)[2] if card.is_file() else ""
    card.write_text(text + (f"\n{OTHER_WEIGHTS}{others}" if others else ""))


def fit(args) -> None:
    torch.set_num_threads(args.threads)
    test_ids = _ids(args.test_subjects)
    have = lambda s: subject_cache(s, args.per_class, args.variety).exists()  # noqa: E731
    val_ids = _ids(args.val_subjects) if args.val_subjects else []
    if set(val_ids) & set(test_ids):
        raise SystemExit("--val-subjects must not include test subjects (choices are never tuned on them)")
    train_ids = [s for s in _ids(args.subjects) if s not in test_ids and s not in val_ids and have(s)]
    # more subjects at fewer gestures each: more people and camera set-ups for the same rendering time
    extra_ids = [s for s in _ids(args.extra_subjects) if s not in test_ids and s not in val_ids
                 and subject_cache(s, args.extra_per_class, args.variety).exists()] if args.extra_subjects else []
    xte, yte, _, _ = load_subjects(test_ids, args.memory, args.per_class, variety=args.variety)
    if args.early_stand > 0 and args.teleop_share > 0:
        raise SystemExit("--early-stand and --teleop-share both fill the stand budget: use one")
    if args.early_stand > 0:
        x_all, y_all, s_all, early_all = load_subjects(train_ids, args.memory, args.per_class, partial=True,
                                                          variety=args.variety)
        print(f"early-partial windows labelled stand: {int(early_all.sum())}")
    else:
        x_all, y_all, s_all, _ = load_subjects(train_ids, args.memory, args.per_class, variety=args.variety)
        early_all = None
    if extra_ids:
        if early_all is not None:
            raise SystemExit("--extra-subjects with --early-stand is not supported")
        x_ex, y_ex, s_ex, _ = load_subjects(extra_ids, args.memory, args.extra_per_class, variety=args.variety)
        x_all, y_all = np.concatenate([x_all, x_ex]), np.concatenate([y_all, y_ex])
        s_all = np.concatenate([s_all, s_ex])
        train_ids = train_ids + extra_ids
    if args.teleop_share > 0:  # teleoperation windows, labelled stand ("no command"), share the same budget
        x_tel = load_teleop(_ids(args.teleop_seeds), args.memory, args.variety)
        print(f"teleoperation windows labelled stand: {len(x_tel)}")
        x_all = np.concatenate([x_all, x_tel])
        y_all = np.concatenate([y_all, np.full(len(x_tel), gm.CLASSES.index("stand"))])
        s_all = np.concatenate([s_all, np.full(len(x_tel), -1)])
        early_all = np.arange(len(y_all)) >= len(y_all) - len(x_tel)
    print(flush=True)
    print(f"train subjects {train_ids}: {np.bincount(y_all, minlength=6)}; "
          f"test subjects {test_ids}: {np.bincount(yte, minlength=6)} (windows per class)")
    jitter = Jitter(args.scale, args.rotate, args.gain) if (args.scale or args.rotate or args.gain) else None
    if val_ids:
        xva, yva, _, _ = load_subjects(val_ids, args.memory, args.per_class, variety=args.variety)
        print(f"validation subjects {val_ids}: {np.bincount(yva, minlength=6)}")
    run_ids = [args.run_index] if args.run_index >= 0 else list(range(args.runs))
    for run in run_ids:
        rng = np.random.default_rng(SEED + run)
        x, y = balance_stand(x_all, y_all, rng, ratio=args.stand_ratio, early=early_all,
                             early_share=args.early_stand or args.teleop_share)
        val_f: list[list[float]] = []

        # validation subjects only: the test subjects stay unseen until the end
        def score_val(epoch, model, val_f=val_f):
            fv = f_scores(confusion(model, xva, yva))
            val_f.append(fv.tolist())
            print(f"  epoch {epoch + 1}: validation macro F {100 * fv.mean():.2f}%  "
                  + " ".join(f"{c}={100 * v:.1f}" for c, v in zip(gm.CLASSES, fv)), flush=True)

        res = train(x, y, epochs=args.epochs, seed=SEED + run, lr=args.lr, momentum=args.momentum,
                    cosine=args.cosine, jitter=jitter, mirror=args.mirror,
                    init=gm.load(args.init) if args.init else None, on_epoch=score_val if val_ids else None)
        cm = confusion(res.model, xte, yte)
        f = f_scores(cm)
        record = {"run": run, "seed": SEED + run, "train_windows": len(y), "train_s": res.seconds,
                  "f": f.tolist(), "macro_f": float(f.mean()), "loss": res.losses, "confusion": cm.tolist(),
                  "memory": args.memory, "epochs": args.epochs, "lr": args.lr, "momentum": args.momentum,
                  "cosine": args.cosine, "train_subjects": train_ids, "test_subjects": test_ids,
                  "jitter": None if jitter is None else vars(jitter) | {"shift_px": 4},
                  "val_subjects": val_ids, "val_f_per_epoch": val_f, "early_stand": args.early_stand,
                  "teleop_share": args.teleop_share, "teleop_seeds": args.teleop_seeds if args.teleop_share else "",
                  "variety": args.variety, "mirror": args.mirror, "stand_ratio": args.stand_ratio,
                  "init": args.init,
                  "test_windows": np.bincount(yte, minlength=6).tolist(), "threads": args.threads,
                  "command": " ".join(sys.argv)}
        gm.save(res.model, CACHE / f"{args.tag}run{run}.safetensors")
        (CACHE / f"{args.tag}run{run}.json").write_text(json.dumps(record))
        print(f"run {run}: macro F {100 * f.mean():.2f}%  train {res.seconds / 60:.1f} min  "
              + " ".join(f"{c}={100 * v:.1f}" for c, v in zip(gm.CLASSES, f)), flush=True)
    if args.run_index < 0 and not args.tag:
        report(run_ids, args.ship, xte)


def report(run_ids: list[int], ship: bool, xte: np.ndarray | None = None, tag: str = "") -> None:
    """Summarize runs (CACHE/{tag}run{k}.json + .safetensors); with ship: figures, gesture_fit.json, weights + card."""
    runs = [json.loads((CACHE / f"{tag}run{k}.json").read_text()) for k in run_ids]
    first = runs[0]
    if xte is None:
        xte, _, _, _ = load_subjects(first["test_subjects"], first["memory"], 4, variety=first.get("variety", False))
    shipped = gm.load(CACHE / f"{tag}run{run_ids[0]}.safetensors")
    fs = np.array([r["f"] for r in runs])
    macro = fs.mean(1)
    cm_total = np.sum([np.array(r["confusion"]) for r in runs], axis=0)
    rec_mean, rec_std = recognition_time(shipped, xte)
    summary = {k: first[k] for k in ("memory", "epochs", "lr", "momentum", "cosine", "train_subjects",
                                     "test_subjects", "test_windows", "threads")}
    summary["jitter"] = first.get("jitter")
    summary["early_stand"] = first.get("early_stand", 0.0)
    for k in ("variety", "mirror", "stand_ratio", "init", "teleop_share", "teleop_seeds"):
        summary[k] = first.get(k)
    summary.update({
        "runs": len(runs),
        "macro_f_mean": float(macro.mean()), "macro_f_std": float(macro.std()),
        "f_mean": fs.mean(0).tolist(), "f_std": fs.std(0).tolist(),
        "train_s_mean": float(np.mean([r["train_s"] for r in runs])),
        "train_s_std": float(np.std([r["train_s"] for r in runs])),
        "recognition_ms_mean": 1e3 * rec_mean, "recognition_ms_std": 1e3 * rec_std,
        "confusion": cm_total.tolist(), "per_run": runs,
    })
    out_dir = ROOT / "docs" / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    (CACHE / f"{tag}fit_t{first['memory']}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k not in ("per_run", "confusion")}, indent=1))
    if ship:
        plot(cm_total, fs.mean(0), fs.std(0), out_dir)
        (out_dir / "gesture_fit.json").write_text(json.dumps(summary, indent=1))
        card = {k: summary[k] for k in ("memory", "epochs", "lr", "momentum", "cosine", "train_subjects",
                                        "test_subjects")}
        card["jitter"] = summary["jitter"]
        card.update({k: summary[k] for k in ("variety", "mirror", "stand_ratio", "teleop_share", "teleop_seeds")})
        card["init"] = Path(summary["init"]).name if summary["init"] else ""
        card["macro_f_run0"] = runs[0]["macro_f"]
        card["seed"] = runs[0]["seed"]
        gm.save(shipped, gm.SHIPPED, card=card)
        write_card(summary, runs[0], runs[0]["command"])
        print(f"shipped {gm.SHIPPED}")


def score(args) -> None:
    """A model's offline F-scores on the windows of some (held-out) subjects."""
    torch.set_num_threads(args.threads)
    x, y, _, _ = load_subjects(_ids(args.test_subjects), args.memory, args.per_class, variety=args.variety)
    cm = confusion(gm.load(args.model), x, y)
    f = f_scores(cm)
    out = {"model": args.model or "shipped", "test_subjects": args.test_subjects, "variety": args.variety,
           "windows": np.bincount(y, minlength=len(gm.CLASSES)).tolist(), "macro_f": float(f.mean()),
           "f": dict(zip(gm.CLASSES, map(float, f), strict=True)), "confusion": cm.tolist(),
           "command": " ".join(sys.argv)}
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


def eval_clips(args) -> None:
    """The shipped model on tools/make_gesture_dataset.py clips (the paper's protocol: one clip, one label)."""
    from tqdm import tqdm

    from make_gesture_dataset import decode  # tools/ is on sys.path when this script runs
    from teleopd.gesture.motion import MotionImager

    torch.set_num_threads(args.threads)
    model = gm.load(args.model)
    with np.load(args.clips) as z:  # read each array once (NpzFile decompresses on every access)
        d = {k: z[k] for k in ("frames", "skeleton", "clip_start", "clip_len", "label", "z_ref_m", "intrinsics",
                               "gesture_names", "joint_names")}
    names = [str(n) for n in d["gesture_names"]]
    t = int(model_memory(args.model))
    images, labels = [], []
    for c in tqdm(range(len(d["label"])), desc="clips", mininterval=10):
        a, n = int(d["clip_start"][c]), int(d["clip_len"][c])
        depth = decode(d["frames"][a:a + n], float(d["z_ref_m"][c]))
        imager = MotionImager(t)
        for i in range(0, n, STEP):  # 15 fps like the recognizer
            sk = d["skeleton"][a + i]
            joints = None if np.isnan(sk).any() else {j: sk[k].tolist() for k, j in enumerate(d["joint_names"])}
            imager.push(depth[i], tuple(float(v) for v in d["intrinsics"][c]), joints)
        images.append(imager.image())
        labels.append(gm.CLASSES.index(names[int(d["label"][c])]))
    cm = confusion(model, np.stack(images), np.asarray(labels))
    f = f_scores(cm)
    out = {"clips": args.clips, "n": len(labels), "memory": t, "macro_f": float(f.mean()),
           "f": dict(zip(gm.CLASSES, map(float, f))), "confusion": cm.tolist(), "command": " ".join(sys.argv)}
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


def labelled_windows(path: str, t: int = 30, hz: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """(probabilities, labels) of the judged windows in an eval_gesture_online.py --traces file.

    Labelled as the training windows are (module doc): a gesture when the window ends between 0.2 s
    before and 0.53 s after its end and holds >= 70 % of it, stand when it holds <= 10 % of any gesture.
    """
    with np.load(path) as d:
        stream, stamp, probs, segs = d["stream"], d["stamp"], d["probs"], d["segments"]
    keep, labels = [], []
    for i, (k, st) in enumerate(zip(stream, stamp, strict=True)):
        if np.isnan(st):
            continue  # a reset marker, not a window
        e = int(round(st * hz))
        mine = segs[segs[:, 0] == k]
        covs = [coverage(int(round(a * hz)), int(round(b * hz)), e, t) for _, a, b, _ in mine]
        best = int(np.argmax(covs)) if covs else -1
        if best < 0 or covs[best] <= 0.1:
            keep.append(i)
            labels.append(gm.CLASSES.index("stand"))
        elif covs[best] >= 0.7 and -3 <= e - int(round(mine[best, 2] * hz)) <= 8:
            keep.append(i)
            labels.append(int(mine[best, 3]))
    return probs[keep], np.asarray(labels)


def calibrate(args) -> None:
    """Fit the temperature on --fit traces, report ECE on --test traces, optionally write it into the weights."""
    from teleopd.gesture.calibration import expected_calibration_error, fit_temperature, scaled

    def load(paths):
        parts = [labelled_windows(p) for p in paths.split(",")]
        return np.concatenate([p for p, _ in parts]), np.concatenate([y for _, y in parts])

    p_fit, y_fit = load(args.fit)
    p_test, y_test = load(args.test)
    temperature = fit_temperature(p_fit, y_fit)

    def ece(p, y):
        return expected_calibration_error(p.max(1), p.argmax(1) == y)

    out = {"temperature": temperature, "fit_windows": len(y_fit), "test_windows": len(y_test),
           "fit_ece_raw": ece(p_fit, y_fit), "fit_ece_calibrated": ece(scaled(p_fit, temperature), y_fit),
           "test_ece_raw": ece(p_test, y_test), "test_ece_calibrated": ece(scaled(p_test, temperature), y_test),
           "test_accuracy": float(np.mean(p_test.argmax(1) == y_test)), "command": " ".join(sys.argv)}
    print(json.dumps(out, indent=1))
    if args.plot:
        reliability_plot(p_test, y_test, temperature, args.plot)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    if args.write:
        model = gm.load(args.model)
        model.temperature = temperature
        gm.save(model, Path(args.model) if args.model else gm.SHIPPED, card=gm.card(args.model))
        print(f"temperature {temperature:.3f} written into {args.model or gm.SHIPPED}")


def reliability_plot(p: np.ndarray, y: np.ndarray, temperature: float, path: str, bins: int = 10) -> None:
    """Accuracy against confidence of the windows' top class, raw and calibrated, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from teleopd.gesture.calibration import expected_calibration_error, scaled

    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    ax.plot([0, 1], [0, 1], color="grey", lw=1, ls="--")
    for q, name in ((p, "raw softmax"), (scaled(p, temperature), f"T = {temperature:.2f}")):
        conf, ok = q.max(1), q.argmax(1) == y
        which = np.minimum((conf * bins).astype(int), bins - 1)
        xs = [conf[which == k].mean() for k in range(bins) if (which == k).any()]
        ys = [ok[which == k].mean() for k in range(bins) if (which == k).any()]
        ax.plot(xs, ys, marker="o", label=f"{name} (ECE {100 * expected_calibration_error(conf, ok):.1f} %)")
    ax.set_xlabel("window confidence (top class)")
    ax.set_ylabel("accuracy")
    ax.set_title("Calibration, judged windows of the test people", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def model_memory(path: str) -> int:
    """Memory size t a shipped model was trained with (model card), default the config's."""
    from teleopd.config import GestureConfig

    return int(gm.card(path).get("memory", GestureConfig().window_frames))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="render and cache per-subject windows")
    r.add_argument("--subjects", default="0-11")
    r.add_argument("--per-class", type=int, default=5)
    r.add_argument("--variety", action="store_true", help="back-to-back streams, sensor profiles by subject")
    f = sub.add_parser("fit", help="train, evaluate cross-subject, report")
    f.add_argument("--subjects", default="0-11")
    f.add_argument("--test-subjects", default="9,10,11")
    f.add_argument("--per-class", type=int, default=5)
    f.add_argument("--memory", type=int, default=30, choices=MEMORIES)
    f.add_argument("--runs", type=int, default=3)
    f.add_argument("--epochs", type=int, default=12)
    f.add_argument("--lr", type=float, default=0.01)
    f.add_argument("--momentum", type=float, default=0.9)
    f.add_argument("--threads", type=int, default=1)
    f.add_argument("--cosine", action="store_true", help="cosine-anneal the learning rate to 0")
    f.add_argument("--run-index", type=int, default=-1, help="train only this run (parallel runs; then `merge`)")
    f.add_argument("--ship", action="store_true", help="write figures and ship run 0's weights")
    f.add_argument("--val-subjects", default="", help="hold these training subjects out; score them every epoch")
    f.add_argument("--scale", type=float, default=0.0, help="augmentation: ± relative scale jitter (0: off)")
    f.add_argument("--rotate", type=float, default=0.0, help="augmentation: ± rotation jitter in degrees")
    f.add_argument("--gain", type=float, default=0.0, help="augmentation: ± relative intensity gain jitter")
    f.add_argument("--early-stand", type=float, default=0.0,
                   help="share of the stand budget given to a gesture's first-half windows labelled stand")
    f.add_argument("--teleop-share", type=float, default=0.0,
                   help="share of the stand budget given to teleoperation windows (render-teleop), labelled stand")
    f.add_argument("--teleop-seeds", default="1000-1039", help="scenario seeds of those windows (not eval seeds)")
    f.add_argument("--tag", default="", help="prefix of the run files (experiments that must not be merged)")
    f.add_argument("--variety", action="store_true", help="the subjects and teleoperation scenes of render --variety")
    f.add_argument("--mirror", type=float, default=0.0,
                   help="augmentation: share of windows mirrored, point_left/right swapped (left-handed)")
    f.add_argument("--stand-ratio", type=float, default=1.5, help="stand windows kept, × the mean gesture-class count")
    f.add_argument("--init", default="", help="fine-tune: start from these weights (.safetensors)")
    f.add_argument("--extra-subjects", default="", help="more training subjects, rendered with --extra-per-class")
    f.add_argument("--extra-per-class", type=int, default=1, help="gestures per class of the --extra-subjects renders")
    t = sub.add_parser("render-teleop", help="render and cache teleoperation-scenario windows (negatives)")
    t.add_argument("--seeds", default="1000-1039")
    t.add_argument("--variety", action="store_true", help="sensor profiles by seed (recipe)")
    m = sub.add_parser("merge", help="summarize runs trained with --run-index (and ship the first)")
    m.add_argument("--runs", default="0,1,2")
    m.add_argument("--ship", action="store_true")
    m.add_argument("--tag", default="", help="the runs' --tag")
    c = sub.add_parser("clips", help="evaluate a model on make_gesture_dataset.py clips")
    c.add_argument("--clips", default=str(ROOT / "data" / "gestures_s1.npz"))
    c.add_argument("--model", default="")
    c.add_argument("--threads", type=int, default=1)
    c.add_argument("--json", default="")
    o = sub.add_parser("score", help="offline F-scores of a model on rendered subjects' windows")
    o.add_argument("--model", default="")
    o.add_argument("--test-subjects", default="7,8,9")
    o.add_argument("--per-class", type=int, default=4)
    o.add_argument("--memory", type=int, default=30, choices=MEMORIES)
    o.add_argument("--variety", action="store_true")
    o.add_argument("--threads", type=int, default=1)
    o.add_argument("--json", default="")
    k = sub.add_parser("calibrate", help="fit the temperature on recognizer traces (eval_gesture_online.py --traces)")
    k.add_argument("--fit", required=True, help="comma-separated traces (.npz) to fit on")
    k.add_argument("--test", required=True, help="comma-separated traces (.npz) to report the calibration on")
    k.add_argument("--model", default="", help="the weights the traces came from (default: shipped)")
    k.add_argument("--write", action="store_true", help="store the temperature in those weights' metadata")
    k.add_argument("--json", default="")
    k.add_argument("--plot", default="", help="reliability diagram (PNG)")
    args = ap.parse_args()
    if args.cmd == "calibrate":
        calibrate(args)
    elif args.cmd == "score":
        score(args)
    elif args.cmd == "clips":
        eval_clips(args)
    elif args.cmd == "merge":
        torch.set_num_threads(1)
        report(_ids(args.runs), args.ship, tag=args.tag)
    elif args.cmd == "render-teleop":
        torch.set_num_threads(1)
        for scenario in TELEOP_SCENARIOS:
            for seed in _ids(args.seeds):
                print(render_teleop(scenario, seed, args.variety), flush=True)
    elif args.cmd == "render":
        torch.set_num_threads(1)
        for sid in _ids(args.subjects):
            print(render_subject(sid, args.per_class, variety=args.variety), flush=True)
    else:
        fit(args)


if __name__ == "__main__":
    main()

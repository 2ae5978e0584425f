"""Paper 1 Table 2 analog: per-frame vs temporal filters on simulated pick-and-place sequences.

    .venv/bin/python tools/eval_hand_filters.py                       # render + classify + score (seeds 0-9)
    .venv/bin/python tools/eval_hand_filters.py --tune-seeds 100-109  # pick the LLR parameters on other seeds (rule 14)

Each sequence is teleopd.sim's `pick_and_place` scenario (~200 frames at 30 fps): it is rendered,
every frame goes through the daemon's own crop (`crop_hand`, cached in --cache) and the CNN, and
the filters run on the resulting p_closed stream. Scoring follows paper 1 §4.3: transition frames (the hand
closing/opening, truth kind "half") are ignored; the paper's Q-consecutive filter is also scored
with its Q-frame allowance after each change, as the paper does. Our filter is scored strictly
(no allowance). The mean switch delay is measured from the first clear frame of the new state.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from teleopd.config import HandConfig
from teleopd.hand.classifier import HandClassifier
from teleopd.hand.crop import ORIENTS, SIDE, crop_hand, crop_settings
from teleopd.hand.filters import ConsecutiveFilter, LlrFilter, PerFrameFilter, run
from teleopd_train.hand.scoring import score_sequence, segments

FPS = 30.0


def parse_seeds(text: str) -> list[int]:
    """'0-9' or '0,3,5'."""
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",") if s]


def variant_key(representation: str, orient: str) -> str:
    """Cache key of one crop variant: "segmented", "binarized_forearm", ..."""
    return representation if orient == "none" else f"{representation}_{orient}"


def render_sequence(cfg: HandConfig, seed: int, sensor_profile: str = "kinect_v1") -> dict[str, np.ndarray]:
    """Render pick_and_place(seed) and crop every frame with the daemon's crop (both representations)."""
    from teleopd.sim.profiles import profile
    from teleopd.sim.scenarios import play

    sensor = profile(sensor_profile)
    intrinsics = sensor.intrinsics
    cfgs = {variant_key(rep, orient): dataclasses.replace(cfg, representation=rep, orient=orient)
            for rep in ("binarized", "segmented") for orient in ORIENTS}
    images = {key: [] for key in cfgs}
    ok, truth, transition, kinds = [], [], [], []
    for frame, gt, _step in play("pick_and_place", seed=seed, sensor=sensor):
        body = next((b for b in frame.bodies if b["body_id"] == gt["body_id"]), None)
        joint = body["joints"][f"hand_{cfg.side}"] if body else None
        elbow = body["joints"].get(f"elbow_{cfg.side}") if body else None
        for key, c in cfgs.items():
            crop = crop_hand(frame.depth, intrinsics, joint, c, elbow)
            images[key].append(crop.image if crop.ok else np.zeros((SIDE, SIDE), np.float32))
        ok.append(crop.ok)
        truth.append({"open": 0, "closed": 1}.get(gt["hand"], -1))
        transition.append(bool(gt["transition"]))
        kinds.append(gt["hand_pose"])
    closed_kind = "thumb_straight" if "thumb_straight" in kinds else "fist"
    return {**{key: np.array(v, np.float16) for key, v in images.items()}, "ok": np.array(ok),
            "truth": np.array(truth, np.int8), "transition": np.array(transition, bool),
            "closed_kind": np.array(closed_kind)}


def load_sequences(seeds: list[int], cache: Path, model: str, cfg: HandConfig,
                   sensor_profile: str = "kinect_v1") -> dict[int, dict]:
    """Per-seed crops (rendered once, cached in `cache`) classified by `model`: p is NaN when unknown
    (no crop, or the stage would abstain: calibrated confidence below cfg.uncertain_below or a crop
    outside the model's training range)."""
    store: dict[str, np.ndarray] = dict(np.load(cache, allow_pickle=False)) if cache.exists() else {}
    # crops of another preprocessing (K, T, occluder margin) are stale: render again
    preprocessing = json.dumps({**crop_settings(cfg), "profile": sensor_profile, "orients": list(ORIENTS)})
    if str(store.get("preprocessing", "")) != preprocessing:
        store = {"preprocessing": np.array(preprocessing)}
    missing = [s for s in seeds if f"{s}|ok" not in store]
    for s in tqdm(missing, desc="render+crop", unit="seq"):
        for k, v in render_sequence(cfg, s, sensor_profile).items():
            store[f"{s}|{k}"] = v
    if missing:
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(cache, **store)
    clf = HandClassifier.load(model or None)
    out = {}
    for s in seeds:
        d = {k: store[f"{s}|{k}"] for k in ("ok", "truth", "transition", "closed_kind")}
        images = store[f"{s}|{variant_key(clf.representation, clf.orient)}"].astype(np.float32)
        p = clf.predict_batch(images)
        conf = np.array([max(c, 1 - c) for c in map(clf.calibrated, p.tolist())])
        keep = d["ok"] & (conf >= cfg.uncertain_below) & np.array([clf.in_distribution(im) for im in images])
        d["p"] = np.where(keep, p, np.nan).astype(np.float32)
        d["abstained"] = d["ok"] & ~keep
        out[s] = d
    return out


def filters(q: int, threshold: float, clip: float) -> dict[str, tuple]:
    """name -> (factory, allowance)."""
    return {
        "per-frame": (PerFrameFilter, 0),
        f"Q={q} (paper, {q}-frame allowance)": (lambda: ConsecutiveFilter(q), q),
        f"Q={q} strict": (lambda: ConsecutiveFilter(q), 0),
        f"LLR (T={threshold:g}, clip={clip:g}) strict": (lambda: LlrFilter(threshold, clip), 0),
        f"LLR (T={threshold:g}, clip={clip:g}), {q}-frame allowance": (lambda: LlrFilter(threshold, clip), q),
    }


def score_all(seqs: dict[int, dict], q: int, threshold: float, clip: float) -> dict[str, list]:
    out: dict[str, list] = {}
    for name, (make, allowance) in filters(q, threshold, clip).items():
        rows = []
        for d in seqs.values():
            p = [None if np.isnan(x) else float(x) for x in d["p"]]
            states = run(make(), p)
            rows.append(score_sequence(d["truth"], d["transition"], states, FPS, allowance))
        out[name] = rows
    return out


def delay_split(seqs: dict[int, dict], threshold: float, clip: float) -> dict[str, tuple[float, float, float, int]]:
    """Where the LLR's switch delay from the label flip comes from, per direction ("closed" = open -> closed).

    Per true change: the CNN's lag (the flip to the first frame whose per-frame label is the new state)
    and the filter's frames after it, with the abstained frames among them; (delay, cnn, filter,
    abstained) in ms, mean over the changes, and their count.
    """
    rows: dict[str, list] = {"closed": [], "open": []}
    for d in seqs.values():
        p = [None if np.isnan(x) else float(x) for x in d["p"]]
        states = run(LlrFilter(threshold, clip), p)
        truth = d["truth"]
        segs = segments(truth, ~d["transition"] & (truth >= 0))
        for (_, prev_end, _), (_, _, new) in zip(segs, segs[1:]):
            flip = prev_end + int(np.flatnonzero(truth[prev_end:] == new)[0])
            hit = np.flatnonzero(states[prev_end:] == new)
            if not hit.size:
                continue
            switch = prev_end + int(hit[0])
            seen = [i for i in range(prev_end, switch + 1) if p[i] is not None and (p[i] >= 0.5) == bool(new)]
            cnn = seen[0] if seen else switch
            abstained = sum(p[i] is None for i in range(cnn, switch + 1))
            rows["closed" if new == 1 else "open"].append((switch - flip, cnn - flip, switch - cnn, abstained))
    ms = 1000.0 / FPS
    return {k: (*(float(v) * ms for v in np.mean(r, axis=0)), len(r)) for k, r in rows.items() if r}


# The LLR grid of the tuning rule: a clip above threshold / 2 lets two confident frames switch.
GRID_THRESHOLDS = (1.5, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 14, 16, 20)
GRID_CLIPS = (0.75, 1, 1.5, 2, 3, 4, 5, 6, 8)


def tune(seqs: dict[int, dict], max_delay_ms: float) -> tuple[tuple[float, float] | None, list]:
    """LLR (threshold, clip) chosen on tuning sequences by a fixed rule (docs/results/hand.md, rules 14, 18).

    Only clip < threshold: one frame, however confident, never switches. Admissible: no spurious
    switch (a gripper that opens by itself drops the object) and a mean switch delay from the truth
    label flip (the target's delay) <= max_delay_ms. Among those the highest strict accuracy; within
    0.1 point of it, the highest threshold (most evidence per switch), then the smallest clip (least
    said by one frame). None when no setting is admissible: the caller keeps its own.
    """
    grid = []
    for t, c in itertools.product(GRID_THRESHOLDS, GRID_CLIPS):
        if c >= t:  # one frame could switch alone (rule 18)
            continue
        rows = score_all(seqs, 15, t, c)[f"LLR (T={t:g}, clip={c:g}) strict"]
        acc = float(np.mean([r.accuracy for r in rows]))
        delay = float(np.mean([d for r in rows for d in r.label_delays_ms]))
        spur = sum(r.spurious_switches for r in rows) / sum(r.minutes for r in rows)
        grid.append((t, c, acc, delay, spur))
    ok = [g for g in grid if g[3] <= max_delay_ms and g[4] == 0]
    if not ok:
        return None, grid
    top = max(g[2] for g in ok)
    best = max((g for g in ok if g[2] >= top - 0.001), key=lambda g: (g[0], -g[1]))
    return (best[0], best[1]), grid


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--tune-seeds", default="", help="choose LLR threshold/clip on these seeds first")
    ap.add_argument("--model", default="")
    ap.add_argument("--q", type=int, default=15)
    ap.add_argument("--threshold", type=float, default=HandConfig().llr_threshold)
    ap.add_argument("--clip", type=float, default=HandConfig().llr_clip)
    ap.add_argument("--max-delay-ms", type=float, default=100.0,
                    help="tuning: admissible mean switch delay from the truth label flip")
    ap.add_argument(
        "--cache", default="", help="rendered crops of the sequences (default data/hand_pnp_eval[_PROFILE].npz)"
    )
    ap.add_argument("--sensor-profile", default="kinect_v1", help="simulated camera (teleopd.sim.profiles)")
    ap.add_argument("--uncertain-below", type=float, default=HandConfig().uncertain_below,
                    help="abstain as the stage does (0 = never)")
    ap.add_argument("--json", default="")
    ap.add_argument("--delay-split", action="store_true", help="also split the LLR's delay: CNN lag + filter")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    # crop as the model was trained (K, T, occluder measures from its metadata)
    cfg = dataclasses.replace(HandConfig(), **HandClassifier.load(args.model or None).preprocessing,
                              uncertain_below=args.uncertain_below)
    suffix = "" if args.sensor_profile == "kinect_v1" else f"_{args.sensor_profile}"
    cache = Path(args.cache or f"data/hand_pnp_eval{suffix}.npz")
    tuning = {}
    if args.tune_seeds:
        tseqs = load_sequences(parse_seeds(args.tune_seeds), cache, args.model, cfg, args.sensor_profile)
        chosen, grid = tune(tseqs, args.max_delay_ms)
        print(f"tuning on seeds {args.tune_seeds}: (threshold, clip, accuracy, delay from the label flip, "
              "spurious/min), admissible first")
        for g in sorted(grid, key=lambda g: (g[4] > 0 or g[3] > args.max_delay_ms, -g[2]))[:8]:
            print(f"  T={g[0]:g} clip={g[1]:g}: {100 * g[2]:.2f}%  {g[3]:.0f} ms  {g[4]:.2f}/min")
        if chosen:
            args.threshold, args.clip = chosen
            print(f"chosen: threshold={args.threshold:g} clip={args.clip:g}\n")
        else:
            print(f"no admissible setting: kept threshold={args.threshold:g} clip={args.clip:g}\n")
        tuning = {"tune_seeds": args.tune_seeds, "max_delay_ms": args.max_delay_ms, "admissible": chosen is not None,
                  "grid": [dict(zip(("threshold", "clip", "accuracy", "label_delay_ms", "spurious_per_min"), g))
                           for g in grid]}
    seeds = parse_seeds(args.seeds)
    seqs = load_sequences(seeds, cache, args.model, cfg, args.sensor_profile)
    scores = score_all(seqs, args.q, args.threshold, args.clip)
    names = list(scores)
    print("| seq | closed as | frames | " + " | ".join(names) + " |")
    print("|---|---|---|" + "---|" * len(names))
    for i, s in enumerate(seeds):
        print(f"| {s} | {seqs[s]['closed_kind']} | {len(seqs[s]['p'])} | "
              + " | ".join(f"{100 * scores[n][i].accuracy:.2f}%" for n in names) + " |")

    def summary(idx: list[int], label: str) -> None:
        if not idx:
            return
        cells = []
        for n in names:
            a = np.array([scores[n][i].accuracy for i in idx]) * 100
            cells.append(f"{a.mean():.2f}% ± {a.std(ddof=1) if len(a) > 1 else 0:.2f}%")
        print(f"| {label} | | | " + " | ".join(cells) + " |")

    summary(list(range(len(seeds))), "**mean ± sd**")
    summary([i for i, s in enumerate(seeds) if str(seqs[s]["closed_kind"]) == "fist"], "fist sequences")
    summary([i for i, s in enumerate(seeds) if str(seqs[s]["closed_kind"]) == "thumb_straight"],
            "thumb-straight sequences")
    print()
    print("| filter | mean switch delay (from first clear frame) | (from the truth label flip) | missed switches "
          "| spurious switches / min |")
    print("|---|---|---|---|---|")
    result = {"seeds": seeds, "threshold": args.threshold, "clip": args.clip, "q": args.q, "model": args.model,
              "tuning": tuning, "filters": {}}
    for n in names:
        rows = scores[n]
        delays = [d for r in rows for d in r.delays_ms]
        flips = [d for r in rows for d in r.label_delays_ms]
        spur = sum(r.spurious_switches for r in rows) / sum(r.minutes for r in rows)
        print(f"| {n} | {np.mean(delays):.0f} ms | {np.mean(flips):.0f} ms | {sum(r.missed_switches for r in rows)} "
              f"| {spur:.2f} |")
        result["filters"][n] = {"accuracy": [r.accuracy for r in rows], "delay_ms": float(np.mean(delays)),
                                "label_delay_ms": float(np.mean(flips)),
                                "missed": sum(r.missed_switches for r in rows), "spurious_per_min": spur}
    if args.delay_split:
        split = delay_split(seqs, args.threshold, args.clip)
        print("\n| LLR switch to | changes | delay from the label flip | = CNN's first new label | + filter "
              "| (abstained frames in it) |\n|---|---|---|---|---|---|")
        for k, (delay, cnn, filt, ab, n) in split.items():
            print(f"| {k} | {n} | {delay:.0f} ms | {cnn:.0f} ms | {filt:.0f} ms | {ab:.0f} ms |")
        result["delay_split"] = split
    per_frame = np.concatenate([seqs[s]["p"] for s in seeds])
    abstained = int(sum(seqs[s]["abstained"].sum() for s in seeds))
    print(
        f"\nunknown frames: {int(np.isnan(per_frame).sum())} of {len(per_frame)} ({abstained} abstained as uncertain)"
    )
    result.update(profile=args.sensor_profile, uncertain_below=args.uncertain_below, abstained=abstained,
                  unknown=int(np.isnan(per_frame).sum()), frames=len(per_frame))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Online gesture recognition on continuous simulated streams: Levenshtein accuracy, idle triggers, delay.

    .venv/bin/python tools/eval_gesture_online.py --subjects 7,8,9 --gestures 10 --idle-seconds 30
    .venv/bin/python tools/eval_gesture_online.py --scenario gestures --seeds 0-4   # teleopd.sim.scenarios
    .venv/bin/python tools/eval_gesture_online.py --scenario teleop --seeds 0-9     # false triggers while operating

Each subject performs `--gestures` random commands with `--gaps` (default 1.5–4 s) of standing between
them, then stands idle for `--idle-seconds` (a fresh seed: none of these performances was trained on);
`--gaps 0.3-1.0` gives back-to-back commands. The recognizer samples at 15 Hz by the frames' stamps, so
only those frames are rendered; each goes through the GestureRecognizer exactly as in the daemon
(depth + skeleton + stamp).

--scenario gestures plays the simulator's own `gestures` scenario instead (teleopd.sim.scenarios: the
six gestures in random order with only 0.5–1.0 s of standing between them, a random subject), every
frame at 30 fps through the recognizer, followed by the `idle` scenario's standing (at most its 10 s).
--scenario teleop plays `pick_and_place` and `two_people`, where the user operates the arm (reaches,
grasps, carries; a second person walks by) and performs no command: every event is a false trigger.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from teleopd.config import GestureConfig
from teleopd.gesture import model as gm
from teleopd.gesture.calibration import expected_calibration_error
from teleopd.gesture.motion import body_box
from teleopd.gesture.recognizer import TRACE_LEVELS, GestureRecognizer
from teleopd.sim import Sensor
from teleopd.sim.profiles import profile
from teleopd.sim.streams import FPS, StreamPlan, plan_stream, render_stream
from teleopd_train.gesture.scoring import Segment, event_outcomes, score_stream

EVAL_SEED = 777


def _push_all(recs, events, spent, depth, intrinsics, joints, stamp, log, truth):
    """One frame into every recognizer (one per model); their events and push times accumulate per model."""
    for k, rec in enumerate(recs):
        t0 = time.perf_counter()
        r = rec.push(depth, intrinsics, joints, stamp)
        spent[k] += time.perf_counter() - t0
        if r is not None:
            events[k].append((r.label, r.stamp_s, r.confidence, r.probabilities[r.label]))
            if log:
                log(f"  [{k}] {stamp:7.2f}s event {r.label} ({r.confidence:.2f}); truth now {truth}")


MIRROR_LABELS = {"point_left": "point_right", "point_right": "point_left"}


def mirrored(depth: np.ndarray, joints: dict | None, sensor) -> tuple[np.ndarray, dict | None]:
    """A frame seen in a mirror (left and right swapped in the image and the skeleton): a left-handed user."""
    flip = depth[:, ::-1].copy()
    if joints is None:
        return flip, None
    k = (sensor.width - 1 - 2 * sensor.cx) / sensor.fx  # pixel u -> width-1-u at depth z: x -> k z - x

    def side(name: str) -> str:
        return re.sub("left|right", lambda m: "right" if m.group() == "left" else "left", name)

    return flip, {side(j): [k * float(p[2]) - float(p[0]), float(p[1]), float(p[2])] for j, p in joints.items()}


def run_stream(recs: list[GestureRecognizer], plan: StreamPlan, seed: int, step: int, log=None, sensor=None,
               mirror: bool = False):
    """Per model: events [(label, stamp, confidence, calibrated probability)] and push seconds; frames.

    Only the frames the recognizer samples (every step-th of 30 fps) are rendered and pushed, and only
    the window around the body the recognizer cuts (render_stream box_of): the same computation as
    pushing every full frame, at a fraction of the rendering cost. Every model sees the same frames.
    """
    sensor = sensor or Sensor()
    for rec in recs:
        rec.reset()
    events: list[list] = [[] for _ in recs]
    spent = [0.0] * len(recs)
    n = 0
    for f in render_stream(plan, seed, sensor, box_of=body_box, step=step):
        n += 1
        depth, joints = mirrored(f.depth, f.joints, sensor) if mirror else (f.depth, f.joints)
        _push_all(recs, events, spent, depth, sensor.intrinsics, joints, f.stamp_s, log, f.label)
    return events, spent, n


# --scenario: the simulator scenarios played one after the other per seed
SCENARIO_STREAMS = {"gestures": ("gestures", "idle"), "teleop": ("pick_and_place", "two_people")}


def run_scenario(recs: list[GestureRecognizer], scenario: str, seed: int, idle_s: float, log=None,
                 drop: float = 0.0, sensor=None, step: int = 1):
    """Per model events and push seconds; segments, duration and frames of a --scenario set at 30 fps.

    "gestures": scenario `gestures` then at most 10 s of `idle`; "teleop": `pick_and_place` then
    `two_people`, where no command is performed (every event is a false trigger). The controlling body
    is chosen as the daemon does (`select_body`). drop: each frame is lost before the recognizer with
    this probability (seeded); the recognizer picks its 15 Hz samples from the frames that arrive by their stamps.
    Without drop only the frames it samples (every `step`-th) are rendered.
    """
    from itertools import islice

    from teleopd.safety import select_body
    from teleopd.sim.scenarios import play

    sensor = sensor or Sensor()
    for rec in recs:
        rec.reset()
    events: list[list] = [[] for _ in recs]
    spent = [0.0] * len(recs)
    segs: list = []
    n, cur = 0, None
    every = 1 if drop > 0 else step  # with losses the recognizer picks its samples from what arrives
    streams = [islice(play(name, seed, sensor, every=every), int(min(idle_s, 10.0) * FPS / every)) if name == "idle"
               else play(name, seed, sensor, every=every) for name in SCENARIO_STREAMS[scenario]]
    lost = np.random.default_rng([seed, 31337]).random(10**6) < drop
    for stream in streams:
        engaged = None
        for frame, truth, what in stream:
            stamp = n * every / FPS
            label = truth["gesture"]
            if label != "stand" and (cur is None or cur[0] != label):
                cur = [str(label), stamp, stamp]
                segs.append(cur)
            elif label != "stand":
                cur[2] = stamp
            else:
                cur = None
            body = None if what.skip else select_body(iter(frame.bodies), engaged)
            if body is not None and body != engaged:
                if engaged is not None:
                    for rec in recs:
                        rec.reset()  # another user: a motion window never mixes two
                engaged = body
            joints = None if body is None else next(b["joints"] for b in frame.bodies if b["body_id"] == body)
            n += 1
            if lost[n - 1]:
                continue
            _push_all(recs, events, spent, frame.depth, sensor.intrinsics, joints, stamp, log, label)
        for rec in recs:
            rec.reset()  # the next scenario is a new scene with a new user
    return events, spent, [Segment(*s) for s in segs], n * every / FPS, n * every


SETTLE_GRID = [(0, 0.0)] + [(n, level) for n in (1, 2, 3) for level in (0.0007, 0.001, 0.0015)]


def grid_rules(cfg: GestureConfig) -> list[GestureConfig]:
    """The replay grid: threshold × agreeing windows × same-label refractory × settling (960 rules)."""
    return [replace(cfg, threshold=th, consecutive=cons, refractory_s=refr, settle_frames=sf, settle_motion=sm)
            for th in (0.6, 0.7, 0.8, 0.9, 0.95, 0.98) for cons in (1, 2, 3, 4) for refr in (0.8, 1.2, 1.5, 2.0)
            for sf, sm in SETTLE_GRID]


def small_grid_rules(cfg: GestureConfig) -> list[GestureConfig]:
    """A coarser grid for a loaded machine: threshold × agreeing windows × settling, refractory 1.5 s (36 rules)."""
    return [replace(cfg, threshold=th, consecutive=cons, refractory_s=1.5, settle_frames=sf, settle_motion=sm)
            for th in (0.8, 0.9, 0.95, 0.98) for cons in (1, 2, 3) for sf, sm in ((0, 0.0), (1, 0.0015), (2, 0.0015))]


def replay_rule(model: gm.MCCNN, cfg: GestureConfig, traces, tail: float):
    """(pooled StreamScore, events by label) of one rule over recorded traces (no re-rendering)."""
    total, labels = None, Counter()
    for trace, segs, dur in traces:
        ev = [(e.label, e.stamp_s) for e in GestureRecognizer(model, cfg).replay(trace)]
        labels.update(label for label, _ in ev)
        sc = score_stream(segs, ev, dur, tail)
        total = sc if total is None else total + sc
    return total, labels


def grid(model: gm.MCCNN, cfg: GestureConfig, traces, tail: float) -> list[dict]:
    """Re-score the recorded window probabilities under other event-logic settings (no re-rendering)."""
    rows = []
    for c in grid_rules(cfg):
        total, labels = replay_rule(model, c, traces, tail)
        rows.append({"threshold": c.threshold, "consecutive": c.consecutive, "refractory_s": c.refractory_s,
                     "settle_frames": c.settle_frames, "settle_motion": c.settle_motion,
                     "accuracy": total.accuracy, "false_per_min": total.false_per_min,
                     "events": total.events, "edit_distance": total.edit_distance,
                     "delay_median_s": float(np.median(total.delays_s)) if total.delays_s else None,
                     "events_by_label": dict(labels)})
    rows.sort(key=lambda r: (-r["accuracy"], r["false_per_min"]))
    for r in rows[:12]:
        print(f"grid: th {r['threshold']:.2f} cons {r['consecutive']} refr {r['refractory_s']:.1f} "
              f"settle {r['settle_frames']}/{r['settle_motion']:.4f}: "
              f"acc {100 * r['accuracy']:.1f}% false/min {r['false_per_min']:.2f} delay {r['delay_median_s']}")
    return rows


def plot_timeline(model: gm.MCCNN, cfg: GestureConfig, trace, segs, path: str) -> None:
    """One stream's window probabilities, motion level and events, with and without settling, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    windows = [w for w in trace if w is not None]
    t = np.array([st for st, _, _ in windows])
    probs = np.stack([p for _, p, _ in windows])
    level = np.array([lv[0] if len(lv) else 0.0 for _, _, lv in windows])
    fig, (ax_p, ax_m) = plt.subplots(2, 1, figsize=(11, 5), sharex=True, height_ratios=(2, 1))
    colors = dict(zip(model.classes, plt.get_cmap("tab10").colors, strict=False))
    for k, name in enumerate(model.classes):
        ax_p.plot(t, probs[:, k], color=colors[name], lw=1.2, label=name)
    for seg in segs:
        ax_p.axvspan(seg.start_s, seg.end_s, color=colors[seg.label], alpha=0.12)
        ax_p.text(0.5 * (seg.start_s + seg.end_s), 1.12, seg.label, ha="center", fontsize=7, color=colors[seg.label])
    for settle, y, marker in ((cfg.settle_frames, 1.04, "v"), (0, -0.08, "^")):
        r = GestureRecognizer(model, replace(cfg, settle_frames=settle))
        for e in r.replay(trace):
            ax_p.scatter([e.stamp_s], [y], marker=marker, s=40, color=colors[e.label], edgecolor="black", zorder=3)
    ax_p.set_ylim(-0.15, 1.2)
    ax_p.set_ylabel("window probability")
    ax_p.set_title(f"events: ▼ with settling ({cfg.settle_frames} frame < {cfg.settle_motion:g}), ▲ without; "
                   "shaded: the true gesture", fontsize=9)
    ax_p.legend(fontsize=7, ncol=6, loc="lower left", bbox_to_anchor=(0, 1.1))
    ax_m.plot(t, 1e3 * level, color="black", lw=1)
    ax_m.axhline(1e3 * cfg.settle_motion, color="tab:red", ls="--", lw=1, label="settle_motion")
    ax_m.set_ylabel("newest change (×10⁻³)")
    ax_m.set_xlabel("stream time (s)")
    ax_m.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _percent(score) -> str:
    """Levenshtein accuracy as text; it is undefined for a stream without gestures."""
    return f"{100 * score.accuracy:.1f}%" if score.true_gestures else "n/a (no gesture)"


def with_idle_tail(plan: StreamPlan, idle_s: float) -> StreamPlan:
    return replace(plan, duration_s=plan.duration_s + idle_s)


def _ranges(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1)) if part else []
    return out


def summarize(total, per, events_all, spent, frames, cfg, args, model_path) -> dict:
    """One model's figures over all streams, as written to --json."""
    d = np.asarray(total.delays_s)
    conf = np.array([e[3] for e in events_all]) if events_all else np.zeros(0)
    correct = np.array([e[4] for e in events_all], bool) if events_all else np.zeros(0, bool)
    return {
        "model": model_path or "shipped", "sensor_profile": args.sensor_profile, "left_handed": args.left_handed,
        "subjects": args.subjects if not args.scenario else "",
        "gestures": total.true_gestures, "events": total.events,
        "levenshtein_accuracy": total.accuracy if total.true_gestures else None,  # undefined without gestures
        "edit_distance": total.edit_distance,
        "idle_min": total.idle_s / 60, "false_triggers": total.false_triggers,
        "false_per_idle_min": total.false_per_min,
        "minutes": sum(p["duration_s"] for p in per) / 60,
        "events_per_min": total.events / max(sum(p["duration_s"] for p in per) / 60, 1e-9),
        "events_by_label": dict(Counter(e[0] for e in events_all)),
        "delay_s_median": float(np.median(d)) if len(d) else None,
        "delay_s_mean": float(d.mean()) if len(d) else None, "delay_s_max": float(d.max()) if len(d) else None,
        # calibration of the events' calibrated probability of their own label against being right
        "event_ece": expected_calibration_error(conf, correct) if len(conf) else None,
        "event_ece_raw": expected_calibration_error(np.array([e[2] for e in events_all]), correct)
        if len(conf) else None,
        "event_accuracy": float(correct.mean()) if len(correct) else None,
        "push_ms_per_used_frame": 1e3 * spent / max(frames, 1),
        "config": {"sample_hz": cfg.sample_hz, "window_frames": cfg.window_frames, "stride_frames": cfg.stride_frames,
                   "threshold": cfg.threshold, "consecutive": cfg.consecutive, "refractory_s": cfg.refractory_s,
                   "settle_frames": cfg.settle_frames, "settle_motion": cfg.settle_motion},
        "per_subject": per, "command": " ".join(sys.argv),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", default="7,8,9", help="ids and ranges, e.g. 7,8,9 or 300-319")
    ap.add_argument("--gestures", type=int, default=10)
    ap.add_argument("--gaps", default="1.5-4.0", help="seconds of standing between gestures (lo-hi)")
    ap.add_argument("--idle-seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--scenario", choices=["", *SCENARIO_STREAMS], default="",
                    help="gestures: scenario gestures + idle; teleop: pick_and_place + two_people (no command)")
    ap.add_argument("--seeds", default="0-4", help="scenario seeds (with --scenario)")
    ap.add_argument("--model", default="", help="weights; several, comma-separated, are scored on the same renders")
    ap.add_argument("--sensor-profile", default="kinect_v1",
                    help="simulated sensor (teleopd.sim.profiles: resolution, intrinsics, noise)")
    ap.add_argument("--threshold", type=float, default=None)
    ap.add_argument("--consecutive", type=int, default=None)
    ap.add_argument("--refractory", type=float, default=None)
    ap.add_argument("--settle-frames", type=int, default=None)
    ap.add_argument("--settle-motion", type=float, default=None)
    ap.add_argument("--json", default="", help="write the summary here (with several models: one file each, "
                                               "the model's index before the suffix)")
    ap.add_argument("--grid", action="store_true",
                    help="also replay the recorded window scores with other threshold/consecutive/refractory")
    ap.add_argument("--drop", type=float, default=0.0,
                    help="with --scenario: lose each frame before the recognizer with this probability")
    ap.add_argument("--plot", default="", help="write the first stream's timeline (PNG) here")
    ap.add_argument("--traces", default="", help="save every judged window (stamp, probabilities) and the "
                                                 "true segments per stream here (.npz; one per model as for --json)")
    ap.add_argument("--left-handed", action="store_true",
                    help="streams seen in a mirror: left-handed people (point_left and point_right swap)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    over = {k: v for k, v in (("threshold", args.threshold), ("consecutive", args.consecutive),
                              ("refractory_s", args.refractory), ("settle_frames", args.settle_frames),
                              ("settle_motion", args.settle_motion)) if v is not None}
    cfg = replace(GestureConfig(), **over)
    step = round(FPS / cfg.sample_hz)  # streams: render only the frames a 15 Hz recognizer samples
    paths = args.model.split(",")
    recs = [GestureRecognizer(gm.load(p), replace(cfg, model=p)) for p in paths]
    for rec in recs:
        rec.trace = []
    sensor = profile(args.sensor_profile)
    window_s = cfg.window_frames / cfg.sample_hz
    tail = window_s + 0.5  # a gesture stays in the window this long after it ends
    gaps = tuple(float(v) for v in args.gaps.split("-"))
    log = print if args.verbose else None
    traces: list[list] = [[] for _ in recs]  # per model, per stream: (trace, segments, duration)
    totals: list = [None] * len(recs)
    per: list[list] = [[] for _ in recs]
    detail: list[list] = [[] for _ in recs]  # every event with whether it was right, for calibration
    spent = [0.0] * len(recs)
    frames = 0
    if args.scenario:
        streams = [("seed", seed, None) for seed in _ranges(args.seeds)]
    else:
        streams = [("subject", sid, with_idle_tail(plan_stream(args.seed, sid, args.gestures, idle_s=gaps),
                                                   args.idle_seconds)) for sid in _ranges(args.subjects)]
    for kind, ident, plan in streams:
        for rec in recs:
            rec.trace.clear()
        if plan is None:
            events, dt, segs, dur, n = run_scenario(recs, args.scenario, ident, args.idle_seconds, log, args.drop,
                                                    sensor, step)
            frames += n // step
        else:
            segs = [Segment(MIRROR_LABELS.get(lab, lab) if args.left_handed else lab, s, e)
                    for lab, s, e in plan.segments()]
            dur = plan.duration_s
            if log:
                log(f"subject {ident}: " + ", ".join(f"{s.label}@{s.start_s:.1f}-{s.end_s:.1f}" for s in segs))
            events, dt, n = run_stream(recs, plan, args.seed, step, log, sensor, args.left_handed)
            frames += n
        for k, rec in enumerate(recs):
            traces[k].append((list(rec.trace), segs, dur))
            spent[k] += dt[k]
            ev = [(e[0], e[1]) for e in events[k]]
            sc = score_stream(segs, ev, dur, tail)
            totals[k] = sc if totals[k] is None else totals[k] + sc
            right = event_outcomes(segs, ev, tail)
            detail[k] += [(*e, ok) for e, ok in zip(events[k], right, strict=True)]
            per[k].append({kind: ident, "truth": [s.label for s in segs], "events": [e[0] for e in events[k]],
                           "accuracy": sc.accuracy, "false": sc.false_triggers, "idle_s": sc.idle_s,
                           "duration_s": dur})
            print(f"[{k}] {kind} {ident}: accuracy {_percent(sc)}  false {sc.false_triggers} in {sc.idle_s:.0f}s idle  "
                  f"truth {[s.label for s in segs]} events {[e[0] for e in events[k]]}", flush=True)
            if args.traces:
                save_traces(_indexed(args.traces, k, len(recs)), traces[k])
    for k, rec in enumerate(recs):
        summary = summarize(totals[k], per[k], detail[k], spent[k], frames, cfg, args, paths[k])
        print(json.dumps({key: v for key, v in summary.items() if key != "per_subject"}, indent=1))
        if args.grid:
            summary["grid"] = grid(rec.model, cfg, traces[k], tail)
        if args.plot and k == 0:
            plot_timeline(rec.model, cfg, *traces[k][0][:2], args.plot)
        if args.json:
            _indexed(args.json, k, len(recs)).write_text(json.dumps(summary, indent=1))


def _indexed(path: str, k: int, n: int) -> Path:
    """path itself for one model; with several, the model's index before the suffix."""
    out = Path(path)
    return out.with_name(f"{out.stem}.{k}{out.suffix}") if n > 1 else out


def save_traces(path: Path, traces) -> None:
    """Judged windows of every stream and the true segments, as .npz (`load_traces` reads it back).

    Per window: stream index, stamp, probabilities, motion levels; a row with stamp NaN marks a reset.
    """
    rows = [(i, np.nan, None, None) if w is None else (i, w[0], w[1], w[2])
            for i, (trace, _, _) in enumerate(traces) for w in trace]
    segs = [(i, s.start_s, s.end_s, gm.CLASSES.index(s.label)) for i, (_, ss, _) in enumerate(traces) for s in ss]
    blank = np.zeros(len(gm.CLASSES), np.float32)
    levels = np.zeros((len(rows), TRACE_LEVELS), np.float32)
    for k, r in enumerate(rows):
        if r[3] is not None:
            levels[k, :len(r[3])] = r[3][:TRACE_LEVELS]
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(
        tmp, stream=np.array([r[0] for r in rows], np.int32), stamp=np.array([r[1] for r in rows]),
        probs=np.array([blank if r[2] is None else r[2] for r in rows], np.float32).reshape(-1, len(gm.CLASSES)),
        levels=levels, segments=np.array(segs, np.float64).reshape(-1, 4),
        duration=np.array([d for _, _, d in traces]))
    tmp.replace(path)  # a reader never sees half a file; a stopped run keeps its finished streams


def load_traces(path: str) -> list[tuple[list, list[Segment], float]]:
    """The (trace, segments, duration) per stream of a save_traces file, for replays of other rules."""
    with np.load(path) as d:
        stream, stamp, probs, levels, segs, dur = (d[k] for k in ("stream", "stamp", "probs", "levels",
                                                                  "segments", "duration"))
    out = []
    for i, duration in enumerate(dur):
        m = stream == i
        trace = [None if np.isnan(t) else (float(t), p, lv) for t, p, lv in zip(stamp[m], probs[m], levels[m])]
        mine = [Segment(gm.CLASSES[int(c)], float(a), float(b)) for k, a, b, c in segs if int(k) == i]
        out.append((trace, mine, float(duration)))
    return out


if __name__ == "__main__":
    main()

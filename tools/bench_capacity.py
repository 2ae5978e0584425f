"""Benchmark: capacity of one daemon: the most 30-fps sensor streams it sustains (p99 <= 33 ms, one frame, and
at least 99% of frames answered by a JointCommand; goal: >= 8 streams, 16 with gestures off), the highest single-stream
frame rate it sustains, CPU per stream, resident memory, and a latency-vs-load plot.

For N streams the daemon runs with N bindings kinect0..N-1 -> arm0..N-1 (a fresh daemon per N); this process
publishes the N streams from one Zenoh session (phases staggered across the frame period, as independent
sensors would be) and receives every JointCommand in another session. The bench process's own CPU is
reported too: on 2 shared cores the sensor competes with the daemon, so the figures are a lower bound.

    .venv/bin/python tools/bench_capacity.py [--seconds 8] [--max-streams 8] [--plot docs/results/capacity.png]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import sys
import time
from pathlib import Path

import numpy as np

import harness
from teleopd import loopback

FRAME_MS = 1000.0 / 30


def self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def measure(n_streams: int, fps: float, seconds: float, warmup: float, extra_toml: str = "",
            source: str = "sim", daemon_toml: str = "") -> dict:
    """One daemon with `n_streams` bindings, each stream at `fps`: latency, delivery, CPU, RSS."""
    config = daemon_toml + "".join(harness.binding_toml(f"kinect{i}", f"arm{i}", extra_toml) for i in range(n_streams))
    daemon = harness.Daemon(config)
    sensor_sess = loopback.open_session(connect=[daemon.endpoint])
    consumer_sess = loopback.open_session(connect=[daemon.endpoint])
    try:
        daemon.wait_ready(consumer_sess)
        rss_idle = harness.rss_mb(daemon.proc.pid)
        streams = [harness.Stream(f"kinect{i}", phase=i * 0.7, fps=fps, source=source) for i in range(n_streams)]
        sensor = harness.Sensor(sensor_sess, streams)
        consumer = harness.Consumer(consumer_sess)
        next_seq = sensor.run(warmup, 1)
        time.sleep(0.3)
        sensor.sent.clear()
        sensor.late = 0
        main0 = harness.own_cpu_seconds(daemon.proc.pid)
        cpu0, self0, t0 = harness.cpu_seconds(daemon.proc.pid), self_cpu_s(), time.monotonic()
        sensor.run(seconds, next_seq)
        wall = time.monotonic() - t0
        cpu1, self1 = harness.cpu_seconds(daemon.proc.pid), self_cpu_s()
        main1 = harness.own_cpu_seconds(daemon.proc.pid)
        time.sleep(0.5)  # commands still in flight
        ms, missing = harness.latencies_ms(sensor.sent, consumer.first)
        per_stream = {}
        for s in streams:
            x, miss = harness.latencies_ms(sensor.sent, consumer.first, {s.sensor_id})
            per_stream[s.sensor_id] = {**harness.summary(x), "missing": miss}
        status = daemon.status(consumer_sess)
        rss = harness.rss_mb(daemon.proc.pid)
        sensor.close()
        consumer.close()
    finally:
        sensor_sess.close()
        consumer_sess.close()
        daemon.stop()
    sent = len(sensor.sent)
    overwritten = sum(b["frames_overwritten"] for b in status["bindings"])
    processed = sum(b["frames_processed"] for b in status["bindings"])
    # The recognition worker may fall behind without delaying a JointCommand: the frames whose recognition a
    # newer frame replaced are reported beside the criterion, with the recognition latency and batch size.
    rec_skipped = sum(b.get("recognition_overwritten", 0) for b in status["bindings"])
    rec_p99 = max((b["latency_ms"].get("recognition", {}).get("p99") or 0.0) for b in status["bindings"])
    counters = status["counters"]
    batch = counters.get("recognition_frames", 0) / max(counters.get("recognition_batches", 0), 1)
    return {
        "streams": n_streams, "fps": fps, "seconds": round(wall, 2), "frames_sent": sent,
        "latency_ms": harness.summary(ms), "delivered": (sent - missing) / sent if sent else 0.0,
        "frames_without_command": missing, "frames_overwritten_total": overwritten,
        "per_stream": per_stream,
        "daemon_cpu_pct": 100 * (cpu1 - cpu0) / wall,
        "daemon_cpu_pct_per_stream": 100 * (cpu1 - cpu0) / wall / n_streams,
        # The daemon's own interpreter (command path, pairing, publishing) and its recognition process apart.
        "main_cpu_pct": 100 * (main1 - main0) / wall, "child_cpu_pct": 100 * ((cpu1 - cpu0) - (main1 - main0)) / wall,
        "bench_cpu_pct": 100 * (self1 - self0) / wall, "sensor_late_frames": sensor.late,
        "rss_mb_idle": round(rss_idle, 1), "rss_mb": round(rss, 1),
        "decode_errors": status["counters"]["decode_errors_total"], "load1": round(os.getloadavg()[0], 2),
        "recognition_skipped": rec_skipped / processed if processed else 0.0, "recognition_p99_ms": rec_p99,
        "recognition_batch": batch,
    }


def aggregate(runs: list[dict]) -> dict:
    """One point from several passes: medians of every figure (RSS: the largest), and the spread kept."""
    med = lambda key: float(np.median([r[key] for r in runs]))  # noqa: E731
    lat = {k: float(np.median([r["latency_ms"][k] for r in runs])) for k in ("p50", "p99", "max")}
    lat["n"] = int(sum(r["latency_ms"]["n"] for r in runs))
    return {
        **runs[0], "latency_ms": lat, "delivered": med("delivered"), "daemon_cpu_pct": med("daemon_cpu_pct"),
        "daemon_cpu_pct_per_stream": med("daemon_cpu_pct_per_stream"), "bench_cpu_pct": med("bench_cpu_pct"),
        "main_cpu_pct": med("main_cpu_pct"), "child_cpu_pct": med("child_cpu_pct"),
        "rss_mb": max(r["rss_mb"] for r in runs), "load1": med("load1"), "passes": len(runs),
        "recognition_skipped": med("recognition_skipped"), "recognition_p99_ms": med("recognition_p99_ms"),
        "recognition_batch": med("recognition_batch"),
        "p99_passes": [round(r["latency_ms"]["p99"], 2) for r in runs],
        "delivered_passes": [round(100 * r["delivered"], 1) for r in runs],
        "sensor_late_frames": int(sum(r["sensor_late_frames"] for r in runs)),
    }


def sustained(r: dict, min_delivered: float) -> bool:
    return r["latency_ms"]["n"] > 0 and r["latency_ms"]["p99"] <= FRAME_MS and r["delivered"] >= min_delivered


def line(r: dict) -> str:
    lat = r["latency_ms"]
    return (f"{r['streams']:2d} stream(s) @ {r['fps']:.0f} fps: p50 {lat['p50']:6.2f} ms  p99 {lat['p99']:6.2f} ms  "
            f"max {lat['max']:7.2f} ms  delivered {100 * r['delivered']:5.1f}%  daemon CPU {r['daemon_cpu_pct']:5.1f}% "
            f"({r['daemon_cpu_pct_per_stream']:.1f}%/stream; main {r['main_cpu_pct']:.0f}% + recognition process "
            f"{r['child_cpu_pct']:.0f}%)  bench CPU {r['bench_cpu_pct']:.0f}%  "
            f"RSS {r['rss_mb']:.0f} MiB  sensor late {r['sensor_late_frames']}  load {r['load1']}  recognition: "
            f"skipped {100 * r['recognition_skipped']:.1f}% p99 {r['recognition_p99_ms']:.1f} ms "
            f"batch {r['recognition_batch']:.2f}")


def plot(streams: list[dict], rates: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, rows, key, label in ((axes[0], streams, "streams", "30-fps sensor streams"),
                                 (axes[1], rates, "fps", "single-stream frame rate (fps)")):
        x = [r[key] for r in rows]
        ax.plot(x, [r["latency_ms"]["p50"] for r in rows], "o-", label="p50")
        ax.plot(x, [r["latency_ms"]["p99"] for r in rows], "s-", label="p99")
        ax.axhline(FRAME_MS, color="grey", ls="--", lw=1, label="one frame (33 ms)")
        ax2 = ax.twinx()
        ax2.plot(x, [100 * r["delivered"] for r in rows], "^:", color="tab:green", label="delivered %")
        ax2.set_ylim(0, 105)
        ax2.set_ylabel("frames answered (%)", color="tab:green")
        ax.set_xlabel(label)
        ax.set_ylabel("sensor put → JointCommand (ms)")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[0].set_title("latency vs streams (one daemon)")
    axes[1].set_title("latency vs frame rate (one stream)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="measured streaming time per point")
    parser.add_argument("--warmup", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=3, help="passes over the same points; medians reported")
    parser.add_argument("--max-streams", type=int, default=24)
    parser.add_argument("--rates", default="30,60,120,180,240,300,400", help="single-stream frame rates to try")
    parser.add_argument("--min-delivered", type=float, default=0.99, help="fraction of frames that must get a command")
    parser.add_argument("--disable", default="", help="stages to turn off, e.g. gesture or hand,gesture (stages "
                        "whose shipped model does not load are off anyway, and the report says so)")
    parser.add_argument("--config", default="", help="extra TOML for every [[bindings]] table")
    parser.add_argument("--daemon-config", default="", help="extra top-level TOML for the daemon, e.g. "
                        "'recognition_process = false' (the recognition stages in the daemon's own thread)")
    parser.add_argument("--source", choices=["sim", "stick"], default="sim")
    parser.add_argument("--plot", default=str(harness.ROOT / "docs" / "results" / "capacity.png"))
    parser.add_argument("--json", help="write the result here")
    parser.add_argument("--markdown", help="write the docs/BENCHMARKS.md section body here")
    args = parser.parse_args(argv)

    stages_off, notes = harness.stage_toml(args.disable)
    for note in notes:
        print(f"note: {note}")
    args.config = stages_off + args.config
    counts = [n for n in (1, 2, 3, 4, 6, 8, 12, 16, 20, 24, 32) if n <= args.max_streams]
    fps_list = [float(x) for x in args.rates.split(",")]

    def sweep(points: list[tuple[int, float]], stop_early: bool) -> list[dict]:
        out, failed_in_a_row = [], 0
        for n, fps in points:
            r = measure(n, fps, args.seconds, args.warmup, args.config, args.source,
                        args.daemon_config.replace("\\n", "\n") + "\n" if args.daemon_config else "")
            out.append(r)
            print(line(r), flush=True)
            failed_in_a_row = 0 if sustained(r, args.min_delivered) else failed_in_a_row + 1
            if stop_early and failed_in_a_row >= 2:  # two points past the knee say enough
                break
        return out

    # The first pass finds the knee; further passes (--repeat) measure the same points again, and every
    # figure below is the median over the passes, so one noisy moment on the shared machine moves none.
    runs_streams = [sweep([(n, 30.0) for n in counts], True)]
    runs_rates = [sweep([(1, f) for f in fps_list], True)]
    for _ in range(args.repeat - 1):
        runs_streams.append(sweep([(r["streams"], 30.0) for r in runs_streams[0]], False))
        runs_rates.append(sweep([(1, r["fps"]) for r in runs_rates[0]], False))
    streams = [aggregate([run[i] for run in runs_streams]) for i in range(len(runs_streams[0]))]
    rates = [aggregate([run[i] for run in runs_rates]) for i in range(len(runs_rates[0]))]
    if args.repeat > 1:
        print("medians over passes:")
        for r in streams + rates:
            print(line(r), flush=True)
    ok_streams = [r["streams"] for r in streams if sustained(r, args.min_delivered)]
    ok_rates = [r["fps"] for r in rates if sustained(r, args.min_delivered)]
    # "Most streams sustained": the largest N such that every N' <= N was sustained too.
    best = 0
    for r in streams:
        if not sustained(r, args.min_delivered):
            break
        best = r["streams"]
    best_fps = 0.0
    for r in rates:
        if not sustained(r, args.min_delivered):
            break
        best_fps = r["fps"]
    result = {"sweep_streams": streams, "sweep_fps": rates, "max_streams_sustained": best,
              "max_fps_sustained": best_fps, "sustained_streams": ok_streams, "sustained_fps": ok_rates,
              "notes": notes,
              "criterion": f"p99 <= {FRAME_MS:.1f} ms and >= {100 * args.min_delivered:.0f}% of frames answered"}
    print(f"capacity: {best} stream(s) at 30 fps sustained (goal >= 8, 16 with gestures off); "
          f"single stream up to {best_fps:.0f} fps "
          f"({result['criterion']})")
    if args.plot:
        plot(streams, rates, Path(args.plot))
        print(f"plot: {args.plot}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    if args.markdown:
        shown = " ".join(["tools/bench_capacity.py", *(argv if argv is not None else sys.argv[1:])])
        Path(args.markdown).write_text(markdown(result, re.sub(r" --markdown \S+", "", shown), args.plot))
    return result


def markdown(r: dict, command: str, plot_path: str) -> str:
    def rows(points: list[dict]) -> str:
        return "\n".join(
            f"| {p['streams']} | {p['fps']:.0f} | {p['latency_ms']['p50']:.2f} | {p['latency_ms']['p99']:.2f} | "
            f"{p['latency_ms']['max']:.2f} | {100 * p['delivered']:.1f} | {p['daemon_cpu_pct']:.0f} | "
            f"{p['daemon_cpu_pct_per_stream']:.1f} | {p['main_cpu_pct']:.0f} / {p['child_cpu_pct']:.0f} | "
            f"{p['bench_cpu_pct']:.0f} | {p['rss_mb']:.0f} | {p['load1']} | "
            f"{100 * p['recognition_skipped']:.1f} | {p['recognition_p99_ms']:.1f} | {p['recognition_batch']:.2f} | "
            f"{p.get('p99_passes', '')} / {p.get('delivered_passes', '')} |" for p in points)

    head = ("| streams | fps | p50 ms | p99 ms | max ms | answered % | daemon CPU % | CPU %/stream | "
            "of which main / recognition process % | sensor+consumer "
            "CPU % | daemon RSS MiB | load avg (1 min) | recognition skipped % | recognition p99 ms | frames per "
            "batched pass | per pass: p99 ms / answered % |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    rel = Path(plot_path).resolve()
    try:
        rel = rel.relative_to(harness.ROOT / "docs")
    except ValueError:
        pass
    per_stream = [p["daemon_cpu_pct_per_stream"] for p in r["sweep_streams"] if p["streams"] >= 4]
    cpu_note = (
        f" The daemon's own CPU per stream at ≥ 4 streams is {min(per_stream):.1f}–{max(per_stream):.1f} % of one"
        f" core, so one core's worth of daemon CPU carries about {100 / np.median(per_stream):.0f} streams"
        " when nothing else competes for it."
        if per_stream
        else ""
    )
    return f"""Command: `.venv/bin/python {command}` (a fresh daemon per point; sensor and consumer in the bench
process; CPU % is of one core, from /proc, the daemon's and its recognition process's together, RSS their
sum; every figure is the median over {r['sweep_streams'][0].get('passes', 1)} passes over the same points; criterion: {r['criterion']}).{cpu_note} "recognition skipped" is the share of
processed frames whose hand/gesture recognition a newer frame of the same binding replaced while the worker was
busy (their JointCommand went out all the same); "recognition p99" is the skeleton's arrival to its recognition
done, the worst binding's (Status `latency_ms.recognition`).

**{r['max_streams_sustained']} stream(s) at 30 fps sustained** (goal ≥ 8; 16 with gestures off); a single stream sustained up to
**{r['max_fps_sustained']:.0f} fps**.

{head}{rows(r['sweep_streams'])}

Single stream, rising frame rate:

{head}{rows(r['sweep_fps'])}

![latency vs load]({rel})
{"".join(f"{chr(10)}Note: {n}." for n in r.get("notes", []))}
"""  # noqa: E501 (a line here is a line of the generated Markdown)


if __name__ == "__main__":
    main()

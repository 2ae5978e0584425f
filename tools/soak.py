"""Soak: several 30-fps sensor streams into one daemon for a long time; resident memory, latency and loss sampled
over time. Pass criteria: RSS flat, latency flat, and no frame lost beyond the latest-value policy (every
skeleton sent reached the daemon; each was processed or counted as overwritten; each processed frame was
answered by a JointCommand the driver received). Results go to docs/RELIABILITY.md between `<!-- soak -->` markers.

    .venv/bin/python tools/soak.py [--minutes 10] [--streams 4] [--sample-s 10] [--write]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

import harness
from teleopd import loopback

DOC = harness.ROOT / "docs" / "RELIABILITY.md"


STALLED = """
import json, sys, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(conf)
sub = s.declare_subscriber(sys.argv[2], lambda sample: time.sleep(10**6))  # blocks its receive thread for good
print("subscribed", flush=True)
time.sleep(10**6)
"""


def run_soak(streams: int = 4, seconds: float = 600.0, sample_s: float = 10.0, extra_toml: str = "",
             warmup: float = 3.0, log=print, source: str = "stick", stalled_subscriber: str = "") -> dict:
    """Stream, sample, and account for every frame; returns the samples and the totals.

    stalled_subscriber: a key expression; a separate process subscribes to it and never returns from its
    callback (a consumer that subscribes and never reads).
    """
    config = "".join(harness.binding_toml(f"kinect{i}", f"arm{i}", extra_toml) for i in range(streams))
    daemon = harness.Daemon(config)
    sensor_sess = loopback.open_session(connect=[daemon.endpoint])
    consumer_sess = loopback.open_session(connect=[daemon.endpoint])
    samples: list[dict] = []
    stalled = None
    try:
        daemon.wait_ready(consumer_sess)
        if stalled_subscriber:
            stalled = subprocess.Popen([sys.executable, "-c", STALLED, daemon.endpoint, stalled_subscriber],
                                       stdout=subprocess.PIPE, text=True)
            assert stalled.stdout.readline().strip() == "subscribed"
        sensor = harness.Sensor(
            sensor_sess, [harness.Stream(f"kinect{i}", phase=0.7 * i, source=source) for i in range(streams)]
        )
        consumer = harness.Consumer(consumer_sess)
        next_seq = sensor.run(warmup, 1)
        time.sleep(0.5)
        warm_sent = dict(sensor.sent)
        sensor.sent.clear()
        warm_status = daemon.status(consumer_sess)
        stop = threading.Event()
        runner = threading.Thread(target=sensor.run, args=(seconds, next_seq, stop), daemon=True)
        t_start = time.monotonic()
        t_prev_ns = t_cpu_ns = time.monotonic_ns()
        cpu_prev = harness.cpu_seconds(daemon.proc.pid)
        runner.start()
        while runner.is_alive():
            runner.join(timeout=sample_s)
            now_ns = time.monotonic_ns()
            cutoff = now_ns - 500_000_000  # frames put in the last 0.5 s may still be in flight
            window = {k: t for k, t in list(sensor.sent.items()) if t_prev_ns <= t < cutoff}
            ms, missing = harness.latencies_ms(window, consumer.first)
            cpu = harness.cpu_seconds(daemon.proc.pid)
            st = daemon.status(consumer_sess)
            sample = {
                "t_s": round(time.monotonic() - t_start, 1),
                "rss_mb": round(harness.rss_mb(daemon.proc.pid), 2),
                "tree_rss_mb": round(harness.tree_rss_mb(daemon.proc.pid), 2),
                "cpu_pct": round(100 * (cpu - cpu_prev) / ((now_ns - t_cpu_ns) / 1e9), 1),
                "frames": len(window),
                "unanswered": missing,
                **{k: round(v, 3) for k, v in harness.summary(ms).items()},
                "processed": st["counters"]["frames_processed"],
                "overwritten": st["counters"]["frames_overwritten"],
                "decode_errors": st["counters"]["decode_errors_total"],
                "states": {b["robot_id"]: b.get("state") for b in st["bindings"]},
                "load1": round(os.getloadavg()[0], 2),
            }
            samples.append(sample)
            log(f"t={sample['t_s']:6.1f}s rss {sample['rss_mb']:.1f} MiB files once {sample['tree_rss_mb']:.1f} MiB "
                f"cpu {sample['cpu_pct']:.0f}% "
                f"frames {sample['frames']} unanswered {sample['unanswered']} p50 {sample['p50']:.2f} ms "
                f"p99 {sample['p99']:.2f} ms max {sample['max']:.2f} ms overwritten {sample['overwritten']}")
            t_prev_ns, t_cpu_ns, cpu_prev = cutoff, now_ns, cpu
        time.sleep(1.0)
        final = daemon.status(consumer_sess)
        all_ms, _ = harness.latencies_ms(sensor.sent, consumer.first)
        late = sensor.late
        sensor.close()
        consumer.close()
    finally:
        if stalled is not None:
            stalled.kill()
            stalled.wait()
        sensor_sess.close()
        consumer_sess.close()
        rc = daemon.stop()
    # Accounting over the measured part only (warm-up subtracted).
    w = {b["sensor_id"]: b for b in warm_status["bindings"]}
    per_stream = {}
    for b in final["bindings"]:
        sid = b["sensor_id"]
        sent = sum(1 for k in sensor.sent if k[0] == sid)
        answered = sum(1 for k in sensor.sent if k[0] == sid and k in consumer.first)
        per_stream[sid] = {
            "sent": sent, "received": b["skeletons_in"] - w[sid]["skeletons_in"],
            "processed": b["frames_processed"] - w[sid]["frames_processed"],
            "overwritten": b["frames_overwritten"] - w[sid]["frames_overwritten"],
            "answered": answered,
        }
    lost_in_transit = sum(s["sent"] - s["received"] for s in per_stream.values())
    unaccounted = sum(s["received"] - s["processed"] - s["overwritten"] for s in per_stream.values())
    unanswered_processed = sum(s["processed"] - s["answered"] for s in per_stream.values())
    result = {
        "streams": streams, "seconds": seconds, "sample_s": sample_s, "samples": samples,
        "per_stream": per_stream, "latency_ms": harness.summary(all_ms),
        "lost_in_transit": lost_in_transit, "unaccounted": unaccounted, "unanswered_processed": unanswered_processed,
        "decode_errors": final["counters"]["decode_errors_total"], "daemon_exit_code": rc, "sensor_late": late,
        "warmup_frames": len(warm_sent), "source": source, "stalled_subscriber": stalled_subscriber,
    }
    result.update(trends(samples))
    return result


def trends(samples: list[dict]) -> dict:
    """RSS slope and latency drift, ignoring the first sample (allocator warm-up)."""
    s = samples[1:] if len(samples) > 2 else samples
    if len(s) < 2:
        return {"rss_slope_mb_per_min": None, "rss_first_mb": None, "rss_last_mb": None}
    t = np.array([x["t_s"] for x in s]) / 60.0
    rss = np.array([x["rss_mb"] for x in s])
    slope = float(np.polyfit(t, rss, 1)[0])
    third = max(len(s) // 3, 1)
    tree = np.array([x.get("tree_rss_mb", np.nan) for x in s])
    p50 = np.array([x["p50"] for x in s])
    p99 = np.array([x["p99"] for x in s])
    return {
        "rss_slope_mb_per_min": round(slope, 3), "rss_first_mb": float(rss[0]), "rss_last_mb": float(rss[-1]),
        "rss_max_mb": float(rss.max()),
        # Medians of the first and last thirds: a transient allocation spike does not read as a trend.
        "rss_first_third_mb": round(float(np.median(rss[:third])), 2),
        "rss_last_third_mb": round(float(np.median(rss[-third:])), 2),
        "tree_rss_first_third_mb": round(float(np.median(tree[:third])), 2),
        "tree_rss_last_third_mb": round(float(np.median(tree[-third:])), 2),
        "p50_first_third_ms": round(float(np.median(p50[:third])), 3),
        "p50_last_third_ms": round(float(np.median(p50[-third:])), 3),
        "p99_first_third_ms": round(float(np.median(p99[:third])), 3),
        "p99_last_third_ms": round(float(np.median(p99[-third:])), 3),
    }


def verdict(r: dict) -> dict[str, bool]:
    checks = {
        "no frame lost in transit": r["lost_in_transit"] == 0,
        "every received frame processed or counted overwritten": r["unaccounted"] == 0,
        "every processed frame answered by a JointCommand": r["unanswered_processed"] == 0,
        "daemon exited cleanly": r["daemon_exit_code"] == 0,
    }
    if r.get("rss_slope_mb_per_min") is not None:
        growth = r["rss_last_third_mb"] - r["rss_first_third_mb"]
        checks[f"RSS flat (median of the last third - first third = {growth:+.1f} MiB, limit ±5 MiB)"] = (
            abs(growth) < 5.0
        )
        checks["latency flat (last-third p50 within 1.5x of first-third)"] = (
            r["p50_last_third_ms"] <= 1.5 * r["p50_first_third_ms"] + 0.5)
    return checks


def plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [s["t_s"] / 60 for s in r["samples"]]
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    a.plot(t, [s["rss_mb"] for s in r["samples"]], "o-", ms=3, label="RSS, summed")
    a.plot(t, [s.get("tree_rss_mb") for s in r["samples"]], "s-", ms=3, label="RSS, each file once")
    a.set_ylabel("daemon + child (MiB)")
    a.legend()
    a.grid(alpha=0.3)
    b.plot(t, [s["p50"] for s in r["samples"]], "o-", ms=3, label="p50")
    b.plot(t, [s["p99"] for s in r["samples"]], "s-", ms=3, label="p99")
    b.set_ylabel("put → JointCommand (ms)")
    b.set_xlabel("minutes")
    b.grid(alpha=0.3)
    b.legend()
    a.set_title(
        f"soak: {r['streams']} streams at 30 fps, {r['seconds'] / 60:.0f} min, sampled every {r['sample_s']:.0f} s"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def markdown(r: dict, command: str, plot_rel: str) -> str:
    checks = verdict(r)
    lat = r["latency_ms"]
    rows = "\n".join(f"| {s['t_s']:.0f} | {s['rss_mb']:.1f} | {s.get('tree_rss_mb', float('nan')):.1f} | "
                     f"{s['cpu_pct']:.0f} | {s['frames']} | {s['unanswered']} | "
                     f"{s['p50']:.2f} | {s['p99']:.2f} | {s['max']:.2f} | {s.get('load1', '')} |" for s in r["samples"])
    streams = "\n".join(
        f"| {k} | {v['sent']} | {v['received']} | {v['processed']} | {v['overwritten']} | {v['answered']} |"
        for k, v in r["per_stream"].items()
    )
    return f"""Command: `.venv/bin/python {command}` — {r["streams"]} streams of 640×480 depth + skeleton at 30 fps into
one daemon ({r["streams"]} bindings), {r["seconds"] / 60:.1f} min after a warm-up; sensor and driver sessions in the soak
process, the daemon a subprocess{f"; plus a consumer subscribed to `{r['stalled_subscriber']}` whose callback never returns" if r.get("stalled_subscriber") else ""}.

{chr(10).join(f"- {'PASS' if ok else 'FAIL'}: {name}" for name, ok in checks.items())}

Whole run: {lat["n"]} frames, p50 {lat["p50"]:.2f} ms, p99 {lat["p99"]:.2f} ms, max {lat["max"]:.2f} ms (sensor put → JointCommand).
RSS {r["rss_first_mb"]} → {r["rss_last_mb"]} MiB (max {r.get("rss_max_mb")}); medians of the first and last thirds
{r["rss_first_third_mb"]} → {r["rss_last_third_mb"]} MiB (each mapped file counted once: {r.get("tree_rss_first_third_mb")} →
{r.get("tree_rss_last_third_mb")} MiB); least-squares slope {r["rss_slope_mb_per_min"]} MiB/min (first sample
excluded; one transient sample moves it). p50 first third {r["p50_first_third_ms"]} ms → last third {r["p50_last_third_ms"]} ms;
p99 {r["p99_first_third_ms"]} → {r["p99_last_third_ms"]} ms. Decode errors {r["decode_errors"]}; sensor slots missed by the
sensor itself {r["sensor_late"]}.

| stream | sent | received | processed | overwritten (latest-value) | answered |
|---|---|---|---|---|---|
{streams}

![soak]({plot_rel})

{"".join(f"Note: {n}.{chr(10)}" for n in r.get("notes", []))}
<details><summary>Samples</summary>

| t (s) | RSS MiB | RSS, files once, MiB | daemon CPU % | frames | unanswered | p50 ms | p99 ms | max ms | load avg (1 min) |
|---|---|---|---|---|---|---|---|---|---|
{rows}

</details>
"""  # noqa: E501 (a line here is a line of the generated Markdown)


def write_section(text: str, body: str, name: str = "soak") -> str:
    start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
    if pattern.search(text):
        return pattern.sub(lambda _: block, text, count=1)
    return text.rstrip() + f"\n\n## {name}\n\n" + block + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--streams", type=int, default=4)
    parser.add_argument("--sample-s", type=float, default=10.0)
    parser.add_argument("--disable", default="", help="stages to turn off, e.g. gesture or hand,gesture (stages "
                        "whose shipped model does not load are off anyway, and the report says so)")
    parser.add_argument("--config", default="", help="extra TOML for every [[bindings]] table")
    parser.add_argument("--source", choices=["sim", "stick"], default="sim")
    parser.add_argument("--stalled-subscriber", default="", metavar="KEYEXPR",
                        help="also run a consumer that subscribes to KEYEXPR and never reads")
    parser.add_argument("--json", help="write the full result here")
    parser.add_argument("--write", action="store_true", help="write the section of docs/RELIABILITY.md and the plot")
    parser.add_argument("--plot", default=str(harness.ROOT / "docs" / "results" / "soak.png"))
    parser.add_argument("--section", default="soak", help="marker name of the docs/RELIABILITY.md section")
    parser.add_argument("--from-json", help="do not run: report a result saved earlier with --json")
    args = parser.parse_args(argv)
    if args.from_json:
        r = json.loads(Path(args.from_json).read_text())
        r.update(trends(r["samples"]))
    else:
        stages_off, notes = harness.stage_toml(args.disable)
        for note in notes:
            print(f"note: {note}")
        args.config = stages_off + args.config
        r = run_soak(args.streams, args.minutes * 60, args.sample_s, args.config, source=args.source,
                     stalled_subscriber=args.stalled_subscriber)
        r["notes"] = notes
        r["command"] = " ".join(["tools/soak.py", *(argv if argv is not None else sys.argv[1:])])
    checks = verdict(r)
    for name, ok in checks.items():
        print(f"{'PASS' if ok else 'FAIL'}: {name}")
    print(json.dumps({k: v for k, v in r.items() if k != "samples"}, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))
    if args.write:
        plot(r, Path(args.plot))
        shown = r.get("command") or " ".join(["tools/soak.py", *(argv if argv is not None else sys.argv[1:])])
        rel = str(Path(args.plot).resolve().relative_to(harness.ROOT / "docs"))
        text = DOC.read_text() if DOC.exists() else "# Reliability\n"
        DOC.write_text(write_section(text, markdown(r, shown, rel), args.section))
        print(f"wrote {DOC.relative_to(harness.ROOT)}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

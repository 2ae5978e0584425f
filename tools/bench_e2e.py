"""Benchmark: end-to-end latency at 30 fps, one sensor: the sensor's put of a depth+skeleton pair to the
JointCommand received by a subscriber in another process than the daemon (goal: p50 <= 1.5x and p99 <= 2x the floor).

Beside it, in the same run and interleaved round by round, the bare Zenoh floor: the same payloads sent over
the same kind of links to a plain Zenoh + msgpack peer process that decodes both payloads of a frame and then
echoes its skeleton payload back with the daemon's command QoS. The difference is the daemon's own share. The
per-stage breakdown is the daemon's Status `bindings[0].latency_ms` read at the end.

Topology: this process holds the sensor session and the consumer session (separate Zenoh sessions, each
connected to the daemon and to the echo process); the daemon and the echo process are subprocesses. The
latency clock is CLOCK_MONOTONIC, shared by all processes on the machine.

    .venv/bin/python tools/bench_e2e.py [--seconds 10] [--rounds 3] [--no-shared-memory] [--json out.json]
                                        [--update-benchmarks]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

import bench_all
import harness
from teleopd import loopback


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="streaming time per round and target")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved floor/daemon rounds")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds streamed to each target first, not counted")
    parser.add_argument("--disable", default="", help="stages to turn off, e.g. gesture or hand,gesture (stages "
                        "whose shipped model does not load are off anyway, and the report says so)")
    parser.add_argument("--config", help="extra TOML for the daemon's [[bindings]] table (e.g. disable a stage)")
    parser.add_argument("--source", choices=["sim", "stick"], default="sim",
                        help="sim: teleopd.sim pick_and_place frames (ray-cast depth); stick: a drawn stick figure")
    parser.add_argument("--garbage", type=int, default=10,
                        help="a third interleaved target: the daemon with this many bad payloads before each frame "
                             "(0: off)")
    parser.add_argument("--shared-memory", action=argparse.BooleanOptionalAction, default=True,
                        help="Zenoh shared memory between the processes, for sensor, daemon, echo and consumer alike")
    parser.add_argument("--json", help="write the result here")
    parser.add_argument("--markdown", help="write the docs/BENCHMARKS.md section body here")
    parser.add_argument("--update-benchmarks", action="store_true",
                        help="rewrite this run's block of docs/BENCHMARKS.md '## End to end' (<!-- bench:e2e -->, "
                             "or <!-- bench:e2e-noshm --> with --no-shared-memory); the prose around it is not touched")
    args = parser.parse_args(argv)

    stages_off, notes = harness.stage_toml(args.disable)
    for note in notes:
        print(f"note: {note}")
    shm = args.shared_memory
    daemon = harness.Daemon(f"[zenoh]\nshared_memory = {str(shm).lower()}\n"
                            + harness.binding_toml("kinect0", "arm0", stages_off + (args.config or "")))
    echo = harness.Echo(shared_memory=shm)
    endpoints = [daemon.endpoint, echo.endpoint]
    sensor_sess = loopback.open_session(connect=endpoints, shared_memory=shm)
    consumer_sess = loopback.open_session(connect=endpoints, shared_memory=shm)
    try:
        daemon.wait_ready(consumer_sess)
        echo.wait_ready(consumer_sess)
        targets = {
            "floor": (
                harness.Sensor(
                    sensor_sess, [harness.Stream("kinect0", prefix=harness.FLOOR_PREFIX, source=args.source)]
                ),
                harness.Consumer(consumer_sess, f"{harness.FLOOR_PREFIX}/robot/*/joints"),
            ),
            "daemon": (
                harness.Sensor(sensor_sess, [harness.Stream("kinect0", source=args.source)]),
                harness.Consumer(consumer_sess, "teleop/robot/*/joints"),
            ),
        }
        if args.garbage:
            dirty = harness.Sensor(sensor_sess, [harness.Stream("kinect0", source=args.source)])
            dirty.garbage, dirty.garbage_per_frame = harness.garbage_payloads(), args.garbage
            targets["garbage"] = (dirty, targets["daemon"][1])
        seq = {name: 1 for name in targets}
        for name, (sensor, _) in targets.items():  # warm up: links, caches, the IK's cold start
            if name == "garbage":  # the same daemon stream: keep its seq increasing
                seq["garbage"] = seq["daemon"] = sensor.run(args.warmup, seq["daemon"])
            else:
                seq[name] = sensor.run(args.warmup, seq[name])
        time.sleep(0.5)
        counted: dict[str, list] = {name: [] for name in targets}
        missing = {name: 0 for name in targets}
        for _ in range(args.rounds):
            for name, (sensor, consumer) in targets.items():
                sensor.sent.clear()
                key = "daemon" if name == "garbage" else name
                seq[key] = sensor.run(args.seconds, seq[key])
                time.sleep(0.3)  # let the last commands land
                ms, lost = harness.latencies_ms(sensor.sent, consumer.first)
                counted[name].append(ms)
                missing[name] += lost
        status = daemon.status(consumer_sess)
        cpu_daemon = harness.cpu_seconds(daemon.proc.pid)
        rss = harness.rss_mb(daemon.proc.pid)
        late = {name: s.late for name, (s, _) in targets.items()}
        garbage_put = targets["garbage"][0]._garbage_i if "garbage" in targets else 0
        states = targets["daemon"][1].states
        for name, (sensor, consumer) in targets.items():
            sensor.close()
            if name != "garbage":
                consumer.close()
    finally:
        sensor_sess.close()
        consumer_sess.close()
        echo.stop()
        daemon.stop()

    floor = np.concatenate(counted["floor"])
    ours = np.concatenate(counted["daemon"])
    dirty = np.concatenate(counted["garbage"]) if "garbage" in counted else np.zeros(0)
    b = status["bindings"][0]
    result = {
        "fps": 30, "source": args.source, "shared_memory": shm, "notes": notes, "seconds_per_round": args.seconds,
        "rounds": args.rounds, "daemon_ms": harness.summary(ours), "floor_ms": harness.summary(floor),
        "garbage_per_frame": args.garbage, "daemon_with_garbage_ms": harness.summary(dirty),
        "garbage_ratio_p50": float(np.median(dirty) / np.median(ours)) if dirty.size and ours.size else None,
        "daemon_round_p50_ms": [float(np.median(x)) if x.size else None for x in counted["daemon"]],
        "floor_round_p50_ms": [float(np.median(x)) if x.size else None for x in counted["floor"]],
        "daemon_share_p50_ms": float(np.median(ours) - np.median(floor)) if ours.size and floor.size else None,
        "ratio_p50": float(np.median(ours) / np.median(floor)) if ours.size and floor.size else None,
        "frames_without_command": missing,
        "sensor_late_frames": late,
        "command_states": states,
        "status_latency_ms": b["latency_ms"],
        "status_frames": {
            k: b[k] for k in ("skeletons_in", "depth_in", "frames_processed", "frames_overwritten", "depth_unpaired")
        },
        "decode_errors": status["counters"]["decode_errors"], "garbage_put": garbage_put,
        "daemon_rss_mb": round(rss, 1), "daemon_cpu_s_total": round(cpu_daemon, 2),
    }
    print(report(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    shown = " ".join(["tools/bench_e2e.py", *(argv if argv is not None else sys.argv[1:])])
    shown = re.sub(r" --(markdown|json) \S+| --update-benchmarks", "", shown)
    if args.markdown:
        Path(args.markdown).write_text(markdown(result, shown))
    if args.update_benchmarks:
        bench_all.update_doc("e2e" if shm else "e2e-noshm", "End to end", markdown(result, shown))
    return result


def _f(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def garbage_note(r: dict) -> str:
    if not r["daemon_with_garbage_ms"]["n"]:
        return ""
    return (f" With garbage in between (random bytes, truncated frames, NaN joints, v = 2, cycled), valid frames"
            f" took {_f(r['garbage_ratio_p50'])}× the clean p50; the daemon counted"
            f" {sum(r['decode_errors'].values())} decode errors for {r['garbage_put']} bad payloads put.")


def markdown(r: dict, command: str) -> str:
    d, f = r["daemon_ms"], r["floor_ms"]
    ok = d["p50"] <= 1.5 * f["p50"] and d["p99"] <= 2.0 * f["p99"]
    rows = [
        f"| daemon (sensor put → JointCommand received) | {d['n']} | {d['p50']:.2f} | {d['p99']:.2f} | "
        f"{d['max']:.2f} |",
        f"| bare Zenoh floor (same payloads, msgpack echo process) | {f['n']} | {f['p50']:.2f} | {f['p99']:.2f} | "
        f"{f['max']:.2f} |",
    ]
    g = r["daemon_with_garbage_ms"]
    if g["n"]:
        rows.append(
            f"| daemon, {r['garbage_per_frame']} bad payloads put before each frame | {g['n']} | {g['p50']:.2f} | "
            f"{g['p99']:.2f} | {g['max']:.2f} |"
        )
    stages = "\n".join(f"| {k} | {v['p50']:.3f} | {v['p99']:.3f} | {v['max']:.3f} | {v['count']} |"
                       for k, v in r["status_latency_ms"].items())
    return f"""Command: `.venv/bin/python {command}` — one sensor at 30 fps (640×480 mono16 depth + skeleton; source
`{r["source"]}`{": teleopd.sim pick_and_place, ray-cast Kinect v1 depth" if r["source"] == "sim" else ": a stick figure with a circling hand"}), {r["rounds"]} interleaved rounds of {r["seconds_per_round"]:.0f} s per target after a warm-up. Latency is
CLOCK_MONOTONIC from just before the sensor's depth put to the first JointCommand for that frame in a consumer
session; daemon and echo are separate processes.

| path | frames | p50 ms | p99 ms | max ms |
|---|---|---|---|---|
{chr(10).join(rows)}

Daemon's own share at p50: **{_f(r["daemon_share_p50_ms"])} ms** (ratio daemon/floor {_f(r["ratio_p50"])}×); per-round p50 daemon
{[round(x, 2) for x in r["daemon_round_p50_ms"] if x is not None]} ms, floor {[round(x, 2) for x in r["floor_round_p50_ms"] if x is not None]} ms.
Goal p50 ≤ 1.5× and p99 ≤ 2× the floor's (p99 ratio {d["p99"] / f["p99"]:.2f}×): **{"met" if ok else "not met"}**.{garbage_note(r)} Frames without a command: {r["frames_without_command"]["daemon"]}
(daemon), {r["frames_without_command"]["floor"]} (floor); command states seen: {r["command_states"]}.

Per stage, inside the daemon (Status `bindings[0].latency_ms`, ms, last ≤ 1024 frames; `e2e` is the skeleton's
arrival in the daemon to its commands being put):

| stage | p50 | p99 | max | count |
|---|---|---|---|---|
{stages}

Daemon RSS at the end {r["daemon_rss_mb"]} MiB.
{"".join(f"{chr(10)}Note: {n}." for n in r.get("notes", []))}
"""  # noqa: E501 (a line here is a line of the generated Markdown)


def report(r: dict) -> str:
    d, f = r["daemon_ms"], r["floor_ms"]
    lines = [
        f"end to end, 1 sensor at 30 fps, {r['rounds']} rounds x {r['seconds_per_round']:.0f} s, "
        f"{d['n']} frames (daemon) / {f['n']} (floor):",
        f"  daemon: p50 {d['p50']:.2f} ms  p99 {d['p99']:.2f} ms  max {d['max']:.2f} ms   (goal: 1.5x / 2x the floor)",
        f"  floor : p50 {f['p50']:.2f} ms  p99 {f['p99']:.2f} ms  max {f['max']:.2f} ms"
        "   (bare Zenoh + msgpack echo, same payloads)",
    ]
    if r["ratio_p50"] is not None:
        lines.append(
            f"  daemon share p50 {r['daemon_share_p50_ms']:.2f} ms; ratio daemon/floor p50 {r['ratio_p50']:.2f}x; "
            f"per-round p50 daemon {[round(x, 2) for x in r['daemon_round_p50_ms'] if x is not None]} "
            f"floor {[round(x, 2) for x in r['floor_round_p50_ms'] if x is not None]}"
        )
    g = r["daemon_with_garbage_ms"]
    if g["n"]:
        lines.append(f"  daemon with {r['garbage_per_frame']} bad payloads before each frame: p50 {g['p50']:.2f} ms  "
                     f"p99 {g['p99']:.2f} ms  max {g['max']:.2f} ms; ratio to clean p50 {_f(r['garbage_ratio_p50'])}x; "
                     f"bad payloads put {r['garbage_put']}, counted {sum(r['decode_errors'].values())}")
    lines.append(f"  frames without a command: {r['frames_without_command']}; command states {r['command_states']}")
    lines.append("  daemon-internal (Status, ms): " + ", ".join(
        f"{k} p50 {v['p50']:.3f} p99 {v['p99']:.3f}" for k, v in r["status_latency_ms"].items()))
    return "\n".join(lines)


if __name__ == "__main__":
    main()

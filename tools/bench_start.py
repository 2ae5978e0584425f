"""Benchmark: start-up to READY and resident memory of `teleopd run`, against baselines in the same run.

Each start spawns `python -m teleopd run` with $NOTIFY_SOCKET set and times, from the spawn:
- READY: the sd_notify READY=1 datagram (the daemon declares its liveliness token just before it);
- token: the liveliness token seen by a session of this process (connected to the daemon's endpoint);
- models: the log line saying the recognition models are loaded (lazy_recognition), or READY when they
  load before it (lazy_recognition = false, the eager path);
- RSS once the models are loaded (after `--settle` s) and the peak (VmHWM).
Variants, interleaved start by start: the lazy path (the default), the eager path, and `python -c "import
torch"` (spawn to exit) as the baseline every ratio is against. Then, in one process, where RSS goes:
the interpreter, numpy, a Zenoh session, Pinocchio + the shipped URDF (the arm stage), OpenCV, the ONNX
runtime, the models; and, as the memory baseline, the same steps with torch and the models' torch networks
loaded from the same safetensors files (what the daemon ran before its models were ONNX graphs). Last, RSS
while streaming: each binding count again, every binding fed a 30-fps stream (tools/harness.py's rendered
person) for `--stream-s` s; the largest RSS sampled each second, the median over `--stream-repeat` daemons.

    .venv/bin/python tools/bench_start.py [--starts 5] [--bindings 1,8] [--stream-s 20] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import harness
from teleopd import loopback
from teleopd.onnxnet import default_runtime

ROOT = Path(__file__).resolve().parents[1]
PAGE = os.sysconf("SC_PAGE_SIZE")

# Cumulative steps measured in one interpreter: (label, code). RSS is read after each.
MEMORY_STEPS = [
    ("Python interpreter", "pass"),
    ("+ numpy, msgpack", "import numpy, msgpack"),
    ("+ a Zenoh session (shared memory on)", "from teleopd import loopback; s = loopback.open_session()"),
    ("+ Pinocchio, the shipped URDF, IK (one arm stage)",
     "from teleopd.config import BindingConfig; from teleopd.stages.arm import ArmStage; "
     "a = ArmStage(BindingConfig())"),
    ("+ OpenCV (the hand crop; the DNN fallback runtime)", "import cv2"),
    *([("+ onnxruntime (`inference` extra)", "import onnxruntime")] if default_runtime() == "onnxruntime" else []),
    (f"+ hand and gesture models as ONNX graphs on {default_runtime()} (one binding's recognition stages)",
     "from teleopd.stages import build_recognition; r = build_recognition(BindingConfig(), a)"),
    ("+ 7 more bindings' stages",
     "from teleopd.stages import build_stages; more = [build_stages(BindingConfig(sensor_id=f'k{i}', robot_id=f'a{i}'))"
     " for i in range(7)]"),
]
# Baseline in the same run: the first steps, then torch and the torch networks of the same weights files.
TORCH_STEPS = [
    *MEMORY_STEPS[:4],
    ("+ torch", "import torch; torch.set_num_threads(1)"),
    ("+ OpenCV", "import cv2"),
    ("+ hand and gesture models as torch networks (HandNet, MCCNN)",
     "from teleopd.hand import model as hm; from teleopd.gesture import model as gm; h = hm.load(); g = gm.load()"),
]


def rss_mib(pid: int) -> float:
    """The daemon's and its recognition process's resident memory, summed."""
    return harness.rss_mb(pid)


def hwm_mib(pid: int) -> float:
    m = re.search(r"VmHWM:\s+(\d+) kB", Path(f"/proc/{pid}/status").read_text())
    return int(m.group(1)) / 1024 if m else float("nan")


def config_text(bindings: int, lazy: bool) -> str:
    text = f"lazy_recognition = {str(lazy).lower()}\n"
    for i in range(bindings):
        text += f'[[bindings]]\nsensor_id = "kinect{i}"\nrobot_id = "arm{i}"\n'
    return text


def start_once(workdir: Path, bindings: int, lazy: bool, settle_s: float) -> dict:
    """One `teleopd run`: seconds from spawn to READY, token, models loaded; RSS; then SIGTERM."""
    cfg = workdir / f"start-{bindings}-{int(lazy)}.toml"
    cfg.write_text(config_text(bindings, lazy))
    notify_path = workdir / f"notify-{time.monotonic_ns()}"
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(notify_path))
    endpoint = loopback.loopback_endpoint()
    session = loopback.open_session(connect=endpoint)
    token_at: list[float] = []
    sub = session.liveliness().declare_subscriber("teleop/daemon/teleopd0",
                                                  lambda s: token_at.append(time.monotonic()))
    env = {**os.environ, "NOTIFY_SOCKET": str(notify_path), "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "teleopd", "run", "--config", str(cfg), "-l", endpoint],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    loaded_at: list[float] = []
    lines: list[str] = []

    def read_log() -> None:
        for line in proc.stdout:
            lines.append(line)
            if "recognition models loaded" in line:
                loaded_at.append(time.monotonic())

    reader = threading.Thread(target=read_log, daemon=True)
    reader.start()
    ready = None
    notify.settimeout(120)
    try:
        while ready is None:
            data = notify.recv(4096).decode()
            if "READY=1" in data.split("\n"):
                ready = time.monotonic()
        deadline = time.monotonic() + 120
        while lazy and not loaded_at and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.01)
        deadline = time.monotonic() + 5
        while not token_at and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(settle_s)
        rss, hwm = rss_mib(proc.pid), hwm_mib(proc.pid)
    except (OSError, socket.timeout) as e:
        raise RuntimeError(f"daemon did not start ({e}):\n{''.join(lines)}") from None
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        reader.join(timeout=5)
        sub.undeclare()
        session.close()
        notify.close()
        notify_path.unlink(missing_ok=True)
    models = (loaded_at[0] if lazy else ready) if (loaded_at or not lazy) else float("nan")
    return {"ready_s": ready - t0, "token_s": (token_at[0] - t0) if token_at else float("nan"),
            "models_s": models - t0, "rss_mib": rss, "hwm_mib": hwm}


def import_torch_once() -> float:
    """Baseline: seconds from spawn to the exit of `python -c "import torch"`."""
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-c", "import torch"], check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return time.monotonic() - t0


def memory_steps(steps: list[tuple[str, str]]) -> list[tuple[str, float]]:
    """RSS after each of `steps`, all in one fresh interpreter."""
    code = ["import os, sys", f"PAGE = {PAGE}",
            "def rss():\n    return int(open('/proc/self/statm').read().split()[1]) * PAGE / 2**20"]
    for i, (_, step) in enumerate(steps):
        code += [step, f"print('STEP', {i}, rss(), flush=True)"]
    out = subprocess.run([sys.executable, "-c", "\n".join(code)], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    values = {int(m.group(1)): float(m.group(2)) for m in re.finditer(r"STEP (\d+) ([\d.]+)", out.stdout)}
    return [(label, values[i]) for i, (label, _) in enumerate(steps)]


def streaming_rss(bindings: int, seconds: float) -> dict:
    """RSS of a daemon with `bindings` bindings, idle and (largest of 1-s samples) while each gets 30 fps."""
    config = "".join(harness.binding_toml(f"kinect{i}", f"arm{i}") for i in range(bindings))
    daemon = harness.Daemon(config)
    sess = loopback.open_session(connect=[daemon.endpoint])
    try:
        daemon.wait_ready(sess)
        idle = rss_mib(daemon.proc.pid)
        streams = [harness.Stream(f"kinect{i}", phase=i * 0.7, fps=30.0, source="sim") for i in range(bindings)]
        sensor = harness.Sensor(sess, streams)
        feeding = threading.Thread(target=sensor.run, args=(seconds, 1))
        feeding.start()
        samples = []
        while feeding.is_alive():
            time.sleep(1.0)
            samples.append(rss_mib(daemon.proc.pid))
        status = daemon.status(sess)
        sensor.close()
    finally:
        sess.close()
        daemon.stop()
    processed = sum(b["frames_processed"] for b in status["bindings"])
    skipped = sum(b.get("recognition_overwritten", 0) for b in status["bindings"])
    return {"idle": idle, "max": max(samples), "last": samples[-1], "processed": processed,
            "skipped": skipped / processed if processed else 0.0}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=5, help="starts per variant (medians are over these)")
    parser.add_argument("--bindings", default="1,8", help="comma-separated binding counts to start with")
    parser.add_argument("--settle", type=float, default=1.0, help="seconds after the models are loaded before RSS")
    parser.add_argument("--stream-s", type=float, default=20.0, help="seconds of 30-fps streams per RSS point (0: off)")
    parser.add_argument("--stream-repeat", type=int, default=2, help="daemons per streaming point (median)")
    parser.add_argument("--markdown", help="write the docs/BENCHMARKS.md section body here")
    args = parser.parse_args(argv)
    counts = [int(n) for n in args.bindings.split(",")]
    load0 = os.getloadavg()
    runs: dict[tuple[int, bool], list[dict]] = {(n, lazy): [] for n in counts for lazy in (True, False)}
    torch_s: list[float] = []
    with tempfile.TemporaryDirectory(prefix="bench-start-") as tmp:
        for k in range(args.starts):
            torch_s.append(import_torch_once())
            for n in counts:
                order = (True, False) if k % 2 == 0 else (False, True)
                for lazy in order:
                    r = start_once(Path(tmp), n, lazy, args.settle)
                    runs[(n, lazy)].append(r)
                    print(f"start {k} bindings={n} lazy={lazy}: READY {r['ready_s']:.3f} s, "
                          f"token {r['token_s']:.3f} s, models {r['models_s']:.3f} s, RSS {r['rss_mib']:.0f} MiB",
                          flush=True)
    steps, torch_steps = memory_steps(MEMORY_STEPS), memory_steps(TORCH_STEPS)
    streaming: dict[int, list[dict]] = {n: [] for n in counts} if args.stream_s > 0 else {}
    for _ in range(args.stream_repeat if streaming else 0):
        for n in counts:
            streaming[n].append(streaming_rss(n, args.stream_s))
            print(f"streaming bindings={n}: {streaming[n][-1]}", flush=True)
    load1 = os.getloadavg()
    base = float(np.median(torch_s))
    shown = "python tools/bench_start.py" + (f" --starts {args.starts}" if args.starts != 5 else "") \
        + (f" --bindings {args.bindings}" if args.bindings != "1,8" else "") \
        + (f" --stream-s {args.stream_s:g}" if args.stream_s != 20.0 else "") \
        + (f" --stream-repeat {args.stream_repeat}" if args.stream_repeat != 2 else "")
    torch_list = ", ".join(f"{t:.2f}" for t in torch_s)
    md = [f"Command: `.venv/bin/python {shown.removeprefix('python ')}` — {args.starts} starts per variant, "
          f"interleaved; medians. Load average {load0[0]:.1f} at start, {load1[0]:.1f} at the end. Baseline: "
          f"`python -c \"import torch\"`, spawn to exit, **{base:.2f} s** median ({torch_list}).",
          "",
          "| bindings | models load | READY s | token seen s | ratio READY / import torch | models loaded s "
          "| RSS MiB (models loaded) | peak RSS MiB | READY per start s |",
          "|---|---|---|---|---|---|---|---|---|"]
    for n in counts:
        for lazy in (True, False):
            rs = runs[(n, lazy)]

            def med(key: str, rs=rs) -> float:
                return float(np.median([r[key] for r in rs]))

            per_start = ", ".join(f"{r['ready_s']:.2f}" for r in rs)
            md.append(f"| {n} | {'after READY (lazy_recognition, default)' if lazy else 'before READY'} | "
                      f"**{med('ready_s'):.2f}** | {med('token_s'):.2f} | {med('ready_s') / base:.2f} | "
                      f"{med('models_s'):.2f} | **{med('rss_mib'):.0f}** | {med('hwm_mib'):.0f} | "
                      f"{per_start} |")
    for title, rows in (("Where resident memory goes (one interpreter, steps cumulative, `/proc/self/statm`):", steps),
                        ("Memory baseline, same run: the same steps with torch and the torch networks of the same "
                         "weights files:", torch_steps)):
        md += ["", title, "", "| step | RSS MiB | + MiB |", "|---|---|---|"]
        prev = 0.0
        for label, rss in rows:
            md.append(f"| {label} | {rss:.0f} | {rss - prev:+.0f} |")
            prev = rss
    one = steps[-2][1]
    md += ["", f"One binding's stages with their models: **{one:.0f} MiB**, {one / torch_steps[-1][1]:.2f}× the torch "
           f"networks' {torch_steps[-1][1]:.0f} MiB; 7 more bindings' stages add {steps[-1][1] - one:+.1f} MiB."]
    if streaming:
        md += ["", f"RSS while streaming ({args.stream_s:g} s of 30 fps into every binding, every stage on; "
               f"median over {args.stream_repeat} daemons of the largest 1-s sample):", "",
               "| bindings streaming | RSS idle MiB | RSS streaming MiB | per daemon | recognition skipped % |",
               "|---|---|---|---|---|"]
        peak = {n: float(np.median([r["max"] for r in rs])) for n, rs in streaming.items()}
        for n, rs in streaming.items():
            each = ", ".join(f"{r['max']:.0f}" for r in rs)
            md.append(f"| {n} | {np.median([r['idle'] for r in rs]):.0f} | **{peak[n]:.0f}** | {each} | "
                      f"{100 * np.median([r['skipped'] for r in rs]):.1f} |")
        lo, hi = min(peak), max(peak)
        if hi > lo:
            md += ["", f"Per extra streaming binding: **{(peak[hi] - peak[lo]) / (hi - lo):+.1f} MiB** "
                   f"(({peak[hi]:.0f} − {peak[lo]:.0f}) / {hi - lo})."]
    text = "\n".join(md) + "\n"
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text)


if __name__ == "__main__":
    main()

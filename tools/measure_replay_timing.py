"""How faithfully `teleopd replay` keeps the recorded timing: a 30 fps depth+skeleton recording is replayed at
--rate R into a listening session, and each arrival is compared with its scheduled time (the schedule is
aligned on the median offset, so one slow first message does not shift every other one).

    .venv/bin/python tools/measure_replay_timing.py [--frames 150] [--rate 1]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from teleopd import messages, recording
from teleopd.loopback import free_port, open_session
from teleopd.sim.stick import depth, skeleton

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--rate", type=float, default=1.0)
    args = parser.parse_args()
    period_ns = 33_333_333
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.mcap"
        t0 = time.time_ns()
        with open(path, "wb") as f:
            rec = recording.Recorder(f)
            for seq in range(1, args.frames + 1):
                for msg in (depth(seq, stamp_ns=t0 + seq * period_ns), skeleton(seq, stamp_ns=t0 + seq * period_ns)):
                    rec.offer(f"teleop/sensor/kinect0/{'depth' if 'width' in msg else 'skeleton'}",
                              messages.encode(msg), messages.encoding(msg["schema"]), t0 + seq * period_ns)
            rec.close()
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        session = open_session(listen=endpoint)
        arrivals: list[float] = []
        lock = threading.Lock()

        def on_sample(sample):
            now = time.monotonic()
            with lock:
                arrivals.append(now)

        sub = session.declare_subscriber("teleop/sensor/kinect0/skeleton", on_sample)
        subprocess.run([sys.executable, "-m", "teleopd", "replay", str(path), "teleop/sensor/kinect0/skeleton",
                        "--rate", str(args.rate), "-e", endpoint], check=True, cwd=ROOT)
        time.sleep(0.2)
        sub.undeclare()
        session.close()
    got = np.array(arrivals)
    scheduled = np.arange(len(got)) * period_ns / 1e9 / args.rate
    offset = got - got[0] - scheduled
    err_ms = np.abs(offset - np.median(offset)) * 1e3
    print(f"{len(got)} of {args.frames} skeletons at rate {args.rate}: |arrival - schedule| "
          f"p50 {np.percentile(err_ms, 50):.2f} ms, p99 {np.percentile(err_ms, 99):.2f} ms, max {err_ms.max():.2f} ms; "
          f"span of arrivals 2..{len(got)}: {got[-1] - got[1]:.3f} s (scheduled {scheduled[-1] - scheduled[1]:.3f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

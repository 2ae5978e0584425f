"""Live costs: `teleopd sim` (mix, 30 fps) -> `teleopd run`, with `teleopd dashboard` + one headless Chromium
and `teleopd record teleop/**` attached; CPU of each process over the window, what the browser received,
what the dashboard dropped, and what the recorder stored (`teleopd info`).

    .venv/bin/python tools/measure_live.py [SECONDS=20]     (needs /usr/bin/chromium)
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from playwright.sync_api import sync_playwright

from teleopd.loopback import free_port

PY = sys.executable
CONFIG = '[[bindings]]\nsensor_id = "kinect0"\nrobot_id = "arm0"\n[bindings.gesture]\nenabled = false\n'


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def teleopd(tmp: Path, log: str, *args: str) -> subprocess.Popen:
    """A `teleopd` subcommand in a subprocess, its output in `tmp/log`."""
    return subprocess.Popen([PY, "-m", "teleopd", *args], stdout=(tmp / log).open("w"), stderr=subprocess.STDOUT)


def main(seconds: float) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="teleopd-live-"))
    ep, http = f"tcp/127.0.0.1:{free_port()}", f"127.0.0.1:{free_port()}"
    (tmp / "m.toml").write_text(CONFIG)
    daemon = teleopd(tmp, "m_d.log", "run", "--config", str(tmp / "m.toml"), "-l", ep)
    time.sleep(8)
    dash = teleopd(tmp, "m_dash.log", "dashboard", "-e", ep, "--http", http)
    rec = teleopd(tmp, "m_rec.log", "record", str(tmp / "m.mcap"), "-e", ep)
    time.sleep(4)
    sim = teleopd(tmp, "m_sim.log", "sim", "--scenario", "mix", "--seconds", str(seconds), "-e", ep)
    watched = {"daemon": daemon, "dashboard": dash, "recorder": rec}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                     args=["--headless", "--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(f"http://{http}/")
        time.sleep(2)
        c0 = {n: cpu_s(p.pid) for n, p in watched.items()}
        t0 = time.monotonic()
        counts0 = page.evaluate("() => ({...teleop.counts})")
        time.sleep(seconds - 4)
        dt = time.monotonic() - t0
        c1 = {n: cpu_s(p.pid) for n, p in watched.items()}
        counts1 = page.evaluate("() => ({...teleop.counts})")
        stats = json.load(urllib.request.urlopen(f"http://{http}/api/stats"))
        browser.close()
    sim.wait(timeout=60)
    time.sleep(1)
    for p in (rec, dash, daemon):
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)
    print(f"window {dt:.1f} s; CPU % of one core:", {n: round(100 * (c1[n] - c0[n]) / dt, 1) for n in c0})
    print("browser received per second:",
          {k: round((counts1.get(k, 0) - counts0.get(k, 0)) / dt, 1) for k in counts1})
    print("dashboard stats:", stats)
    print((tmp / "m_sim.log").read_text().strip().splitlines()[-1])
    print((tmp / "m_rec.log").read_text().strip().splitlines()[-1])
    subprocess.run([PY, "-m", "teleopd", "info", str(tmp / "m.mcap")])


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seconds", nargs="?", type=float, default=20.0, help="length of the measured window")
    main(parser.parse_args().seconds)

"""Live costs: `teleopd sim` (mix, 30 fps) -> `teleopd run`, with `teleopd dashboard` + one headless Chromium
and `teleopd record teleop/**` attached; CPU of each process over the window, what the browser received,
what the dashboard dropped, and what the recorder stored (`teleopd info`).

    .venv/bin/python tools/measure_live.py [SECONDS=20]     (needs /usr/bin/chromium)
"""
import os, signal, subprocess, sys, time, json
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
from teleopd.loopback import free_port
from playwright.sync_api import sync_playwright
PY = sys.executable
TMP = __import__("tempfile").mkdtemp(prefix="teleopd-live-")
ep = f"tcp/127.0.0.1:{free_port()}"; http = f"127.0.0.1:{free_port()}"
open(f"{TMP}/m.toml", "w").write('[[bindings]]\nsensor_id = "kinect0"\nrobot_id = "arm0"\n[bindings.gesture]\nenabled = false\n')
def cpu(pid):
    f = open(f"/proc/{pid}/stat").read().split(")")[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
d = subprocess.Popen([PY, "-m", "teleopd", "run", "--config", f"{TMP}/m.toml", "-l", ep], stderr=open(f"{TMP}/m_d.log", "w"))
time.sleep(8)
dash = subprocess.Popen([PY, "-m", "teleopd", "dashboard", "-e", ep, "--http", http], stdout=open(f"{TMP}/m_dash.log", "w"), stderr=subprocess.STDOUT)
rec = subprocess.Popen([PY, "-m", "teleopd", "record", f"{TMP}/m.mcap", "-e", ep], stderr=open(f"{TMP}/m_rec.log", "w"))
time.sleep(4)
seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
sim = subprocess.Popen([PY, "-m", "teleopd", "sim", "--scenario", "mix", "--seconds", str(seconds), "-e", ep], stderr=open(f"{TMP}/m_sim.log", "w"))
with sync_playwright() as pw:
    b = pw.chromium.launch(executable_path="/usr/bin/chromium", args=["--headless", "--no-sandbox", "--disable-gpu"])
    page = b.new_page(viewport={"width": 1400, "height": 1000})
    page.goto(f"http://{http}/")
    time.sleep(2)
    c0 = {n: cpu(p.pid) for n, p in (("daemon", d), ("dashboard", dash), ("recorder", rec))}
    t0 = time.monotonic()
    counts0 = page.evaluate("() => ({...teleop.counts})")
    time.sleep(seconds - 4)
    dt = time.monotonic() - t0
    c1 = {n: cpu(p.pid) for n, p in (("daemon", d), ("dashboard", dash), ("recorder", rec))}
    counts1 = page.evaluate("() => ({...teleop.counts})")
    stats = json.load(__import__("urllib.request").request.urlopen(f"http://{http}/api/stats"))
    b.close()
sim.wait(timeout=60)
time.sleep(1)
for p in (rec, dash, d):
    p.send_signal(signal.SIGINT); p.wait(timeout=20)
print(f"window {dt:.1f} s; CPU % of one core:", {n: round(100 * (c1[n] - c0[n]) / dt, 1) for n in c0})
print("browser received per second:", {k: round((counts1.get(k, 0) - counts0.get(k, 0)) / dt, 1) for k in counts1})
print("dashboard stats:", stats)
print(open(f"{TMP}/m_sim.log").read().strip().splitlines()[-1])
print(open(f"{TMP}/m_rec.log").read().strip().splitlines()[-1])
subprocess.run([PY, "-m", "teleopd", "info", f"{TMP}/m.mcap"])

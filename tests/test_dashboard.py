"""The dashboard in a real headless Chromium over real Zenoh: live values, arm FK, screenshots, slow clients."""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh

from teleopd import messages
from teleopd.dashboard.server import depth_preview, project
from teleopd.dashboard.urdf import parse_urdf
from teleopd.robots import default_urdf_path

from .conftest import ROOT, client_session, free_port
from .frames import INTRINSICS, STANDING, skeleton

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
URDF_TEXT = Path(default_urdf_path()).read_text()
ARM_JOINTS = [f"joint_{i}" for i in range(1, 7)]


class DashboardProcess:
    """`teleopd dashboard` listening for Zenoh on a free port and serving HTTP on another."""

    def __init__(self, *extra: str):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.url = f"http://127.0.0.1:{free_port()}/"
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "teleopd", "dashboard", "-l", self.endpoint, "--http", self.url[7:-1], *extra],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
        self.output: list[str] = []
        threading.Thread(target=lambda: self.output.extend(line.rstrip() for line in self.proc.stdout),
                         daemon=True).start()

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not any(line.startswith("dashboard on http://") for line in self.output):
            assert self.proc.poll() is None, "\n".join(self.output)
            assert time.monotonic() < deadline, "dashboard never came up:\n" + "\n".join(self.output)
            time.sleep(0.05)

    def stats(self) -> dict:
        with urllib.request.urlopen(self.url + "api/stats", timeout=5) as r:
            return json.load(r)

    def stop(self) -> int:
        self.proc.terminate()
        try:
            return self.proc.wait(timeout=10)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def dashboard():
    started: list[DashboardProcess] = []

    def start(*extra: str) -> DashboardProcess:
        d = DashboardProcess(*extra)
        started.append(d)
        d.wait_ready()
        return d

    yield start
    for d in started:
        if d.proc.poll() is None:
            d.stop()


def person_depth(seq: int, stamp_ns: int) -> dict:
    """A wall at 3 m with the standing user's silhouette at 2 m and the right hand at 1.5 m."""
    img = np.full((480, 640), 3000, dtype=np.uint16)
    uv = project({k: list(v) for k, v in STANDING.items()}, INTRINSICS)
    cv2.rectangle(img, (int(uv["shoulder_right"][0]), int(uv["head"][1])),
                  (int(uv["shoulder_left"][0]), int(uv["foot_left"][1])), 2000, -1)
    hu, hv = (int(c) for c in uv["hand_right"])
    cv2.circle(img, (hu, hv), 18, 1500, -1)
    img[:, :40] = 0  # the IR shadow column of a real Kinect: no reading
    return messages.depth_frame("kinect0", seq, stamp_ns, img, INTRINSICS)


class FakeDaemonOutputs:
    """What a running daemon publishes, produced by the test (the stages are tested on their own)."""

    def __init__(self, session: zenoh.Session):
        self.s = session
        self.urdf = session.declare_queryable(
            "teleop/robot/arm0/urdf",
            lambda q: q.reply(q.key_expr, URDF_TEXT.encode(), encoding=zenoh.Encoding.TEXT_XML))
        self.token = session.liveliness().declare_token("teleop/daemon/teleopd0")
        self.pubs = {}

    def put(self, key: str, msg: dict) -> None:
        messages.decode(messages.encode(msg))  # everything the test sends is a valid message
        if key not in self.pubs:
            self.pubs[key] = self.s.declare_publisher(key, encoding=zenoh.Encoding(messages.encoding(msg["schema"])))
        self.pubs[key].put(messages.encode(msg))

    def frame(self, seq: int) -> None:
        now = time.time_ns()
        src = {"sensor_id": "kinect0", "seq": seq, "stamp_ns": now - 20_000_000}
        self.put("teleop/sensor/kinect0/depth", person_depth(seq, src["stamp_ns"]))
        self.put("teleop/sensor/kinect0/skeleton", skeleton(seq, stamp_ns=src["stamp_ns"]))
        p = 0.5 + 0.5 * math.sin(seq / 5)
        state = "closed" if p > 0.5 else "open"
        uv = project({"h": list(STANDING["hand_right"])}, INTRINSICS)["h"]
        box = [int(uv[0]) - 25, int(uv[1]) - 25, int(uv[0]) + 25, int(uv[1]) + 25]
        self.put("teleop/sensor/kinect0/hand", messages.make(
            "teleop.HandState", sensor_id="kinect0", seq=seq, stamp_ns=now, body_id=1, hand="right", raw=state,
            p_closed=p, filtered=state, depth_m=1.5, box=box))
        crop = np.zeros((50, 50), np.uint8)
        cv2.circle(crop, (25, 25), 10 + seq % 10, 255, -1)
        self.put("teleop/sensor/kinect0/hand_crop", messages.make(
            "teleop.HandCrop", sensor_id="kinect0", seq=seq, stamp_ns=now, width=50, height=50, encoding="mono8",
            data=crop.tobytes(), box=box))
        q = [0.6 * math.sin(seq / 10 + i) for i in range(6)]
        q[2] = 1.2 + 0.3 * math.sin(seq / 10)  # joint 3 lives in [0.33, 2.79]
        self.put("teleop/robot/arm0/joints", messages.make(
            "teleop.JointCommand", robot_id="arm0", seq=seq, stamp_ns=now, source=src, names=ARM_JOINTS,
            positions=q, velocities=[0.0] * 6, target=[0.3, 0.1 * math.sin(seq / 10), 0.3], reachable=True,
            ik_error_m=0.0004, mode="mirror", state="tracking"))
        self.put("teleop/robot/arm0/gripper", messages.make(
            "teleop.GripperCommand", robot_id="arm0", seq=seq, stamp_ns=now, source=src, command=state, p_closed=p))
        if seq % 15 == 0:
            label = ("circle", "stop", "point_left")[seq // 15 % 3]
            self.put("teleop/sensor/kinect0/gesture", messages.make(
                "teleop.GestureEvent", sensor_id="kinect0", seq=seq, stamp_ns=now, body_id=1, label=label,
                confidence=0.95, scores={label: 0.95}))
        if seq % 10 == 0:
            self.put("teleop/daemon/teleopd0/status", messages.make(
                "teleop.Status", daemon_id="teleopd0", stamp_ns=now, uptime_s=seq / 30,
                counters={"frames_in": 2 * seq, "frames_processed": seq, "frames_overwritten": 0,
                          "decode_errors": {}, "decode_errors_total": 0},
                latency_ms={"e2e": {"p50": 3.1, "p99": 7.9, "max": 9.0, "count": seq}},
                bindings=[{"sensor_id": "kinect0", "robot_id": "arm0", "frames_processed": seq, "last_seq": seq,
                           "state": "tracking"}]))

    def close(self) -> None:
        for pub in self.pubs.values():
            pub.undeclare()
        self.token.undeclare()
        self.urdf.undeclare()


def wait_matching(session: zenoh.Session, key: str, timeout: float = 30.0) -> None:
    pub = session.declare_publisher(key)
    deadline = time.monotonic() + timeout
    while not pub.matching_status.matching:
        assert time.monotonic() < deadline, f"nobody subscribed to {key}"
        time.sleep(0.02)
    pub.undeclare()


def test_depth_preview_and_projection_are_pure_and_small():
    frame = person_depth(1, 0)
    img = depth_preview(messages.decode(messages.encode(frame))["depth"], 160)
    assert img.shape == (120, 160) and img.dtype == np.uint8
    assert img[:, :10].max() == 0  # no reading stays black
    assert img[60, 80] > img[5, 150]  # the person (nearer) is brighter than the wall
    uv = project({"a": [0.0, 0.0, 2.0], "b": [0.0, 0.0, 0.0]}, INTRINSICS)
    assert uv == {"a": [319.5, 239.5], "b": None}
    model = parse_urdf(URDF_TEXT)
    assert model["root"] == "base_link" and [j["name"] for j in model["joints"]][:6] == ARM_JOINTS
    with pytest.raises(ValueError):
        parse_urdf("<robot><link name='a'/><link name='b'/></robot>")  # two roots


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (make system-deps installs it)")
def test_page_shows_live_values_in_headless_chromium(dashboard, tmp_path):
    from playwright.sync_api import sync_playwright

    shots = Path(os.environ.get("TELEOPD_SCREENSHOTS", tmp_path))  # set it to keep them (CI artifacts)
    dash = dashboard()
    s = client_session(dash.endpoint)
    fake = FakeDaemonOutputs(s)
    stop = threading.Event()
    seq = [0]

    def stream():
        while not stop.is_set():
            seq[0] += 1
            fake.frame(seq[0])
            time.sleep(1 / 30)

    errors: list[str] = []
    try:
        wait_matching(s, "teleop/robot/arm0/joints")
        streamer = threading.Thread(target=stream, daemon=True)
        streamer.start()
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
            page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
            external = []
            page.on("request", lambda r: external.append(r.url) if not r.url.startswith((dash.url, "data:", "ws://127.0.0.1")) else None)
            page.goto(dash.url)
            page.wait_for_function("() => window.teleop && window.teleop.model && (teleop.counts.depth || 0) > 3 "
                                   "&& (teleop.counts.joints || 0) > 3 && (teleop.counts.status || 0) > 0 "
                                   "&& teleop.gestures.length > 0", timeout=60_000)
            first = page.evaluate("() => ({seq: teleop.last.joints.seq, depth: teleop.last.depth.seq, "
                                  "p: document.getElementById('hand-p').textContent, "
                                  "info: document.getElementById('depth-info').textContent, "
                                  "state: document.getElementById('arm-state').textContent})")
            page.wait_for_function(f"() => teleop.last.joints.seq > {first['seq'] + 10} "
                                   f"&& teleop.last.depth.seq > {first['depth'] + 5}", timeout=60_000)
            later = page.evaluate("() => ({p: document.getElementById('hand-p').textContent, "
                                  "raw: document.getElementById('hand-raw').textContent, "
                                  "label: document.getElementById('gesture-label').textContent, "
                                  "log: document.querySelectorAll('#gesture-log li').length, "
                                  "alive: document.getElementById('alive').textContent, "
                                  "status: document.getElementById('status').textContent, "
                                  "arm: document.getElementById('arm-info').textContent, "
                                  "state: document.getElementById('arm-state').textContent, "
                                  "conn: document.getElementById('conn').textContent, "
                                  "info: document.getElementById('depth-info').textContent})")
            # What the operator reads moves on: the depth frame number and the commanded target.
            assert later["info"] != first["info"] and later["state"] != first["state"]
            assert later["raw"] in ("open", "closed") and later["p"] != "–"
            assert later["label"] in ("circle", "stop", "point_left") and later["log"] >= 1
            assert later["alive"] == "daemon teleopd0: alive" and later["conn"] == "live"
            assert "frames_processed" in later["status"] and "p50 3.10" in later["status"]
            assert "vp6242_like · 8 movable joints" in later["arm"]  # 6 arm + 2 finger joints
            assert "tracking" in later["state"] and "mirror" in later["state"]

            # The browser's forward kinematics of the URDF agrees with Pinocchio's.
            import pinocchio as pin

            model = pin.buildModelFromXML(URDF_TEXT)
            data = model.createData()
            tool = model.getFrameId("tool0")
            for _ in range(5):
                q = pin.randomConfiguration(model)
                pin.framesForwardKinematics(model, data, q)
                names = [model.names[i] for i in range(1, model.njoints)]
                values = [float(q[model.joints[i].idx_q]) for i in range(1, model.njoints)]
                js = page.evaluate("([n, v]) => teleop.fk(n, v).tool0", [names, values])
                assert np.allclose(js, data.oMf[tool].translation, atol=1e-9), (js, data.oMf[tool].translation)

            shots.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(shots / "dashboard.png"), full_page=True)
            depth_png = page.locator("#depth").screenshot(path=str(shots / "dashboard_depth.png"))
            arm_png = page.locator("#arm").screenshot(path=str(shots / "dashboard_arm.png"))
            browser.close()
        depth_img = cv2.imdecode(np.frombuffer(depth_png, np.uint8), cv2.IMREAD_COLOR)
        arm_img = cv2.imdecode(np.frombuffer(arm_png, np.uint8), cv2.IMREAD_COLOR)
        # The depth canvas shows an image (wall, person, black shadow) with a coloured skeleton on it.
        assert len(np.unique(depth_img.reshape(-1, 3), axis=0)) > 20 and depth_img.std() > 20
        colourful = np.abs(depth_img[..., 0].astype(int) - depth_img[..., 2].astype(int)) > 60
        assert colourful.sum() > 100, "no skeleton/box overlay drawn"
        assert (arm_img.reshape(-1, 3).max(axis=1) > 150).sum() > 500, "no arm drawn"
        assert not errors, errors
        assert not external, f"the page fetched from outside the dashboard: {external}"
    finally:
        stop.set()
        fake.close()
        s.close()
    print(f"screenshots in {shots}")


def test_stalled_browser_drops_frames_not_the_bus(dashboard):
    """A client that never reads its socket: the dashboard keeps taking every sample and drops for that client."""
    dash = dashboard("--depth-fps", "1000")
    s = client_session(dash.endpoint)
    host, port = dash.url[7:-1].rsplit(":", 1)
    stalled = socket.socket()
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect((host, int(port)))
    stalled.sendall(b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                    b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")
    assert b"101" in stalled.recv(12)  # upgraded; from here on it reads nothing
    try:
        wait_matching(s, "teleop/sensor/kinect0/skeleton")
        n = 400
        depth_pub = s.declare_publisher("teleop/sensor/kinect0/depth", congestion_control=zenoh.CongestionControl.BLOCK)
        skel_pub = s.declare_publisher("teleop/sensor/kinect0/skeleton", congestion_control=zenoh.CongestionControl.BLOCK)
        for seq in range(1, n + 1):
            depth_pub.put(messages.encode(person_depth(seq, time.time_ns())))
            skel_pub.put(messages.encode(skeleton(seq)))
        deadline = time.monotonic() + 60
        while (stats := dash.stats())["received"].get("skeleton", 0) < n:
            assert time.monotonic() < deadline, stats
            time.sleep(0.1)
        (client,) = stats["clients"]
        print(f"stalled client: {stats}")
        assert sum(client["dropped"].values()) > 0  # frames dropped for the slow browser...
        assert stats["received"]["skeleton"] == n  # ...while every bus sample was taken in
        depth_pub.undeclare()
        skel_pub.undeclare()
        # Shutting down with the stalled browser still connected: prompt, clean exit.
        t0 = time.monotonic()
        assert dash.stop() == 0, "\n".join(dash.output)
        print(f"dashboard stopped in {time.monotonic() - t0:.2f} s with a stalled client connected")
    finally:
        stalled.close()
        s.close()


def daemon_config() -> str:
    """All stages whose shipped weights exist (the hand and gesture models are trained separately)."""
    text = '[[bindings]]\nsensor_id = "kinect0"\nrobot_id = "arm0"\n'
    for stage in ("hand", "gesture"):
        if not list((ROOT / "teleopd" / stage / "weights").glob("*.safetensors")):
            print(f"note: no shipped {stage} weights yet; {stage} stage disabled for this test")
            text += f"[bindings.{stage}]\nenabled = false\n"
    return text


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (make system-deps installs it)")
def test_page_follows_the_real_daemon(dashboard, daemon, tmp_path):
    """Status, liveliness, URDF, commands and hand crops from `teleopd run`, and the daemon going away."""
    from playwright.sync_api import sync_playwright

    d = daemon(daemon_config())
    s = client_session(d.endpoint)
    errors: list[str] = []
    stop = threading.Event()
    try:
        d.wait_ready(s)
        dash = dashboard("-e", d.endpoint)
        depth_pub = s.declare_publisher("teleop/sensor/kinect0/depth")
        skel_pub = s.declare_publisher("teleop/sensor/kinect0/skeleton")

        def stream():
            seq = 0
            while not stop.is_set():
                seq += 1
                stamp = time.time_ns()
                depth_pub.put(messages.encode(person_depth(seq, stamp)))
                skel_pub.put(messages.encode(skeleton(seq, stamp_ns=stamp)))
                time.sleep(1 / 30)

        streamer = threading.Thread(target=stream, daemon=True)
        streamer.start()
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
            page.goto(dash.url)
            hand_enabled = "[bindings.hand]" not in daemon_config()
            page.wait_for_function(
                "(hand) => teleop.model && teleop.alive.teleopd0 === true && (teleop.counts.status || 0) >= 2 "
                "&& (teleop.counts.joints || 0) > 10 && teleop.last.joints.state === 'tracking' "
                "&& (!hand || ((teleop.counts.hand || 0) > 5 && (teleop.counts.hand_crop || 0) > 5))",
                arg=hand_enabled, timeout=90_000)
            view = page.evaluate("() => ({status: document.getElementById('status').textContent, "
                                 "arm: document.getElementById('arm-info').textContent, "
                                 "alive: document.getElementById('alive').textContent, "
                                 "raw: document.getElementById('hand-raw').textContent})")
            assert "frames_processed" in view["status"] and "kinect0 → arm0" in view["status"]
            assert "vp6242_like" in view["arm"] and view["alive"] == "daemon teleopd0: alive"
            if hand_enabled:
                assert view["raw"] in ("open", "closed", "unknown")
            page.screenshot(path=str(tmp_path / "dashboard_daemon.png"), full_page=True)
            stop.set()
            streamer.join()
            assert d.stop() < 10 and d.proc.returncode == 0
            page.wait_for_function("() => teleop.alive.teleopd0 === false", timeout=30_000)
            assert page.evaluate("() => document.getElementById('alive').textContent") == "daemon teleopd0: gone"
            browser.close()
        assert not errors, errors
    finally:
        stop.set()
        s.close()


def _sim_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("teleopd.sim.publisher") is not None


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (make system-deps installs it)")
@pytest.mark.skipif(not _sim_available(), reason="the simulator's publisher (teleopd sim) is not in this tree yet")
def test_page_updates_while_the_simulator_runs(dashboard, daemon, tmp_path):
    """`teleopd sim` → `teleopd run` → `teleopd dashboard` → Chromium: the page moves with the simulated user."""
    from playwright.sync_api import sync_playwright

    d = daemon(daemon_config())
    s = client_session(d.endpoint)
    sim = None
    errors: list[str] = []
    try:
        d.wait_ready(s)
        dash = dashboard("-e", d.endpoint)
        sim = subprocess.Popen([sys.executable, "-m", "teleopd", "sim", "--scenario", "pick_and_place", "--seed", "1",
                                "-e", d.endpoint, "--log-level", "warning"], cwd=ROOT)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
            page.goto(dash.url)
            page.wait_for_function("() => (teleop.counts.depth || 0) > 3 && (teleop.counts.skeleton || 0) > 10 "
                                   "&& teleop.last.skeleton.bodies.length > 0 && (teleop.counts.joints || 0) > 10",
                                   timeout=120_000)
            first = page.evaluate("() => [teleop.last.depth.seq, teleop.last.skeleton.seq]")
            page.wait_for_function(f"() => teleop.last.depth.seq > {first[0]} && teleop.last.skeleton.seq > {first[1] + 10}",
                                   timeout=120_000)
            page.wait_for_function("() => (teleop.counts.truth || 0) > 0", timeout=60_000)
            assert "pick_and_place" in page.evaluate("() => document.getElementById('scenario').textContent")
            assert page.evaluate("() => document.getElementById('hand-truth').textContent") in ("open", "closed", "unknown") \
                or "(" in page.evaluate("() => document.getElementById('hand-truth').textContent")
            png = page.locator("#depth").screenshot(path=str(tmp_path / "sim_depth.png"))
            page.screenshot(path=str(Path(os.environ.get("TELEOPD_SCREENSHOTS", tmp_path)) / "sim_dashboard.png"),
                            full_page=True)
            browser.close()
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20 and img.std() > 20  # a rendered scene, not a blank
        assert not errors, errors
    finally:
        if sim is not None:
            sim.terminate()
            sim.wait(timeout=20)
        s.close()

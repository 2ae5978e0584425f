"""The dashboard server: Zenoh subscriptions in, one WebSocket per browser out, never blocking the bus.

Zenoh callbacks (Zenoh's threads) decode and shrink each message into a small JSON "view" and hand it
to the event loop. Each browser has a latest-value slot per view kind (depth, hand, joints, ...) and
a short queue for log-like kinds (gesture events): a slow browser gets the newest frame when it is
ready and the frames in between are dropped (and counted), while the bus side only ever overwrites.
"""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import json
import logging
import re
import signal
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import zenoh
from aiohttp import WSMsgType, web

from .. import keys, messages
from ..webauth import RedactingAccessLogger, WebAuth
from .urdf import parse_urdf

log = logging.getLogger("teleopd.dashboard")

STATIC = Path(__file__).resolve().parent / "static"
EVENT_KINDS = {"gesture": 64, "liveliness": 16}  # kinds kept as a log (queue length), not latest-value
DEFAULT_INTRINSICS = {"fx": 580.0, "fy": 580.0, "cx": 319.5, "cy": 239.5}  # Kinect v1, until a depth frame


@dataclass(frozen=True)
class Target:
    """What the dashboard shows."""

    prefix: str = "teleop"
    sensor_id: str = "kinect0"
    robot_id: str = "arm0"
    daemon_id: str = "teleopd0"
    depth_width: int = 160  # preview width in pixels
    depth_fps: float = 15.0  # preview frames per second at most (the rest are not even converted)


def depth_preview(depth: np.ndarray, width: int = 160, near_mm: int = 500, far_mm: int = 4500) -> np.ndarray:
    """A small mono8 image of a depth frame: near is bright, no reading is black (nearest-pixel downscale)."""
    step = max(1, int(np.ceil(depth.shape[1] / width)))
    small = depth[::step, ::step].astype(np.float32)
    scaled = 255.0 - (np.clip(small, near_mm, far_mm) - near_mm) * (235.0 / (far_mm - near_mm))
    return np.where(small > 0, scaled, 0).astype(np.uint8)


def project(joints: dict[str, list[float]], intrinsics: dict[str, float]) -> dict[str, list[float] | None]:
    """Pixel coordinates (u, v) of camera-frame joints; None behind the camera."""
    fx, fy, cx, cy = (intrinsics[k] for k in ("fx", "fy", "cx", "cy"))
    return {name: [round(fx * x / z + cx, 1), round(fy * y / z + cy, 1)] if z > 1e-6 else None
            for name, (x, y, z) in joints.items()}


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


class Views:
    """Turns decoded teleop messages into the JSON the page draws (runs in Zenoh's threads)."""

    def __init__(self, target: Target):
        self.target = target
        self.intrinsics = dict(DEFAULT_INTRINSICS)
        self.image_size = (640, 480)
        self._last_depth = 0.0
        self._lock = threading.Lock()

    def depth(self, msg: dict) -> dict | None:
        now = time.monotonic()
        with self._lock:
            self.intrinsics, self.image_size = msg["intrinsics"], (msg["width"], msg["height"])
            if now - self._last_depth < 1.0 / self.target.depth_fps:
                return None  # throttled before any pixel work
            self._last_depth = now
        img = depth_preview(msg["depth"], self.target.depth_width)
        d = msg["depth"]
        valid = d[d > 0]
        return {"seq": msg["seq"], "stamp_ns": msg["stamp_ns"], "src_w": msg["width"], "src_h": msg["height"],
                "w": img.shape[1], "h": img.shape[0], "img": _b64(img.tobytes()),
                "valid": round(valid.size / d.size, 3), "min_mm": int(valid.min()) if valid.size else 0,
                "max_mm": int(valid.max()) if valid.size else 0}

    def skeleton(self, msg: dict) -> dict:
        with self._lock:
            intr, (w, h) = self.intrinsics, self.image_size
        return {"seq": msg["seq"], "stamp_ns": msg["stamp_ns"], "src_w": w, "src_h": h,
                "bodies": [{"body_id": b["body_id"], "uv": project(b["joints"], intr),
                            "hand_right": b["joints"]["hand_right"], "hand_left": b["joints"]["hand_left"]}
                           for b in msg["bodies"]]}

    @staticmethod
    def hand_crop(msg: dict) -> dict:
        return {"seq": msg["seq"], "w": msg["width"], "h": msg["height"], "box": msg["box"],
                "img": _b64(msg["data"])}

    @staticmethod
    def joints(msg: dict) -> dict:
        now_ns = time.time_ns()
        view = {k: v for k, v in msg.items() if k not in ("schema", "v")}
        src = msg["source"]["stamp_ns"]
        # Both stamps are senders' wall clocks: meaningful when hosts are time-synchronized.
        view["age_ms"] = round((now_ns - src) / 1e6, 2)
        view["daemon_ms"] = round((msg["stamp_ns"] - src) / 1e6, 2)
        return view

    @staticmethod
    def truth(msg: dict) -> dict:
        return {k: v for k, v in msg.items() if k not in ("schema", "v", "joints")}

    @staticmethod
    def plain(msg: dict) -> dict:
        return {k: v for k, v in msg.items() if k not in ("schema", "v", "data", "depth", "image")}


class Client:
    """One browser: latest-value slots per kind, short queues for log kinds, a task that sends."""

    def __init__(self, ws: web.WebSocketResponse, transport: asyncio.BaseTransport | None = None):
        self.ws = ws
        self.transport = transport
        self.task: asyncio.Task | None = None
        self.latest: dict[str, str] = {}
        self.events: deque[tuple[str, str]] = deque()  # (kind, text)
        self.wake = asyncio.Event()
        self.sent = 0
        self.dropped: Counter[str] = Counter()

    def offer(self, kind: str, text: str) -> None:
        if kind in EVENT_KINDS:
            self.events.append((kind, text))
            while len(self.events) > 2 * max(EVENT_KINDS.values()):
                self.dropped[self.events.popleft()[0]] += 1
        else:
            if kind in self.latest:
                self.dropped[kind] += 1  # the browser had not taken the previous one yet
            self.latest[kind] = text
        self.wake.set()

    async def close(self) -> None:
        """Say goodbye if the browser is listening; a stalled one is cut off (shutdown never waits on it)."""
        if self.task is not None:
            self.task.cancel()
        try:
            await asyncio.wait_for(self.ws.close(code=1001, message=b"dashboard stopping"), timeout=1.0)
        except (asyncio.TimeoutError, asyncio.CancelledError, ConnectionError, RuntimeError):
            # (CancelledError: the drain it waited on was the cancelled pump's.)
            if self.transport is not None:
                self.transport.abort()

    async def pump(self) -> None:
        while not self.ws.closed:
            await self.wake.wait()
            self.wake.clear()
            batch = [text for _, text in self.events] + list(self.latest.values())
            self.events.clear()
            self.latest.clear()
            for text in batch:
                try:
                    await self.ws.send_str(text)  # waits while the browser's socket is full
                except (ConnectionError, RuntimeError):
                    return  # the browser went away; its handler cleans up
                self.sent += 1


class Hub:
    """Fans views out to every browser; keeps the newest of each kind (and a short log) for new ones."""

    def __init__(self) -> None:
        self.clients: set[Client] = set()
        self.snapshot: dict[str, str] = {}
        self.log: dict[str, deque[str]] = {k: deque(maxlen=n) for k, n in EVENT_KINDS.items()}  # kind -> texts
        self.received: Counter[str] = Counter()

    def publish(self, kind: str, text: str) -> None:
        """Loop thread only."""
        self.received[kind] += 1
        if kind in EVENT_KINDS:
            self.log[kind].append(text)
        else:
            self.snapshot[kind] = text
        for client in self.clients:
            client.offer(kind, text)

    def greet(self, client: Client) -> None:
        for kind, texts in self.log.items():
            for text in texts:
                client.offer(kind, text)
        for kind, text in self.snapshot.items():
            client.offer(kind, text)

    def stats(self) -> dict[str, Any]:
        return {"received": dict(self.received),
                "clients": [{"sent": c.sent, "dropped": dict(c.dropped)} for c in self.clients]}


class Dashboard:
    """Zenoh side and web side of the dashboard, sharing one Hub."""

    def __init__(self, session: zenoh.Session, target: Target, loop: asyncio.AbstractEventLoop):
        self.session = session
        self.target = target
        self.loop = loop
        self.hub = Hub()
        self.views = Views(target)
        self.bad = Counter()
        self._entities: list = []
        self._urdf_wanted = threading.Event()
        self._urdf_wanted.set()
        self._closing = threading.Event()

    # --- Zenoh side (callbacks run in Zenoh's threads) ---

    def start_zenoh(self) -> None:
        t, p = self.target, self.target.prefix
        views = self.views
        routes = [
            (keys.depth(p, t.sensor_id), "teleop.DepthFrame", "depth", views.depth),
            (keys.skeleton(p, t.sensor_id), "teleop.SkeletonFrame", "skeleton", views.skeleton),
            (keys.hand(p, t.sensor_id), "teleop.HandState", "hand", views.plain),
            (keys.hand_crop(p, t.sensor_id), "teleop.HandCrop", "hand_crop", views.hand_crop),
            (keys.gesture(p, t.sensor_id), "teleop.GestureEvent", "gesture", views.plain),
            (keys.joints(p, t.robot_id), "teleop.JointCommand", "joints", views.joints),
            (keys.gripper(p, t.robot_id), "teleop.GripperCommand", "gripper", views.plain),
            (keys.status(p, t.daemon_id), "teleop.Status", "status", views.plain),
            # The simulator's ground truth, when it runs: shown beside what the daemon recognized.
            (keys.truth(p, t.sensor_id), "teleop.GroundTruth", "truth", views.truth),
        ]
        for key, schema, kind, view in routes:
            self._entities.append(self.session.declare_subscriber(key, self._handler(schema, kind, view)))
        self._entities.append(self.session.liveliness().declare_subscriber(
            f"{p}/daemon/*", self._on_liveliness, history=True))
        self._urdf_thread = threading.Thread(target=self._fetch_urdf_loop, name="urdf", daemon=True)
        self._urdf_thread.start()

    def _handler(self, schema: str, kind: str, view):
        def on_sample(sample: zenoh.Sample) -> None:
            if kind == "depth" and not self.hub.clients:
                return  # nobody watching: skip the pixel work (the newest frame comes soon enough)
            try:
                msg = messages.decode(sample.payload.to_bytes(), expect=schema)
            except messages.MessageError as e:
                self.bad[e.kind] += 1
                return
            body = view(msg)
            if body is not None:
                self._emit(kind, body)

        return on_sample

    def _emit(self, kind: str, body: dict) -> None:
        text = json.dumps({"kind": kind, "recv_ms": time.time_ns() / 1e6, **body})
        if not self._closing.is_set():
            self.loop.call_soon_threadsafe(self.hub.publish, kind, text)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        alive = sample.kind == zenoh.SampleKind.PUT
        self._emit("liveliness", {"daemon_id": key.rsplit("/", 1)[-1], "key": key, "alive": alive})
        if alive and key == keys.liveliness(self.target.prefix, self.target.daemon_id):
            self._urdf_wanted.set()  # a (re)started daemon may serve a different arm

    def _fetch_urdf_loop(self) -> None:
        key = keys.urdf(self.target.prefix, self.target.robot_id)
        while not self._closing.is_set():
            if not self._urdf_wanted.wait(timeout=0.5):
                continue
            try:
                text = self._query_urdf(key)
            except Exception as e:  # session closing, or a bad URDF: say so on the page, retry later
                text, error = None, str(e)
            else:
                error = "" if text else f"no reply on {key}"
            if text:
                try:
                    self._emit("urdf", {"robot_id": self.target.robot_id, **parse_urdf(text)})
                    self._urdf_wanted.clear()
                    continue
                except ValueError as e:
                    error = str(e)
            self._emit("urdf_missing", {"robot_id": self.target.robot_id, "error": error})
            self._closing.wait(2.0)

    def _query_urdf(self, key: str) -> str | None:
        for reply in self.session.get(key, timeout=2.0):
            if reply.ok is not None:
                data = reply.ok.payload.to_bytes()
                if data.lstrip()[:1] == b"<":
                    return data.decode("utf-8")
                msg = messages.decode(data)  # a teleop message carrying the text, should the contract grow one
                return msg.get("urdf")
        return None

    def close_zenoh(self) -> None:
        self._closing.set()
        for entity in reversed(self._entities):
            entity.undeclare()
        self._urdf_thread.join(timeout=3)

    # --- web side ---

    def app(self, auth: WebAuth | None = None) -> web.Application:
        app = web.Application(middlewares=[(auth or WebAuth()).middleware()])
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/api/stats", self._stats)
        app.router.add_get("/api/config", self._config)
        app.router.add_static("/static", STATIC, show_index=False)
        return app

    async def _index(self, request: web.Request) -> web.StreamResponse:
        token = request.query.get("token")
        if not token:
            return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})
        # Opened with ?token=: the page's own assets need it too (a browser sends no header for them).
        html = re.sub(r'"(/static/[^"?]+)"', lambda m: f'"{m[1]}?token={quote(token)}"',
                      (STATIC / "index.html").read_text())
        return web.Response(text=html, content_type="text/html", headers={"Cache-Control": "no-store"})

    async def _config(self, request: web.Request) -> web.Response:
        return web.json_response(dataclasses.asdict(self.target))

    async def _stats(self, request: web.Request) -> web.Response:
        return web.json_response({**self.hub.stats(), "rejected": dict(self.bad)})

    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=20, max_msg_size=1 << 20)
        await ws.prepare(request)
        client = Client(ws, request.transport)
        await ws.send_str(json.dumps({"kind": "hello", **{k: getattr(self.target, k) for k in
                                                         ("sensor_id", "robot_id", "daemon_id", "prefix")}}))
        self.hub.clients.add(client)
        self.hub.greet(client)
        pump = client.task = asyncio.create_task(client.pump())
        link = asyncio.create_task(self._link_report(client))
        try:
            async for msg in ws:  # the page sends nothing that matters; this only notices the close
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.hub.clients.discard(client)
            pump.cancel()
            link.cancel()
        return ws

    @staticmethod
    async def _link_report(client: Client, period_s: float = 2.0) -> None:
        """Tell the page how many views it was sent and how many were dropped for it (it is the slow one)."""
        while True:
            await asyncio.sleep(period_s)
            client.offer("link", json.dumps({"kind": "link", "sent": client.sent,
                                             "dropped": sum(client.dropped.values())}))


def parse_http(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"--http expects HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


async def serve(session_factory, target: Target, http: str, auth: WebAuth | None = None) -> None:
    """Run until SIGINT/SIGTERM; the Zenoh session is always closed."""
    auth = auth or WebAuth()
    loop = asyncio.get_running_loop()
    host, port = parse_http(http)
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    session = session_factory()
    dashboard = Dashboard(session, target, loop)
    runner = None
    try:
        dashboard.start_zenoh()
        runner = web.AppRunner(dashboard.app(auth), handle_signals=False, shutdown_timeout=1.0,
                               access_log_class=RedactingAccessLogger)
        await runner.setup()
        site = web.TCPSite(runner, host, port, ssl_context=auth.ssl)
        await site.start()
        bound = site._server.sockets[0].getsockname() if site._server and site._server.sockets else (host, port)
        print(f"dashboard on {auth.scheme}://{host if ':' not in host else f'[{host}]'}:{bound[1]}/ "
              f"(sensor {target.sensor_id}, robot {target.robot_id}, daemon {target.daemon_id})"
              f"{'; open it with ?token=<the token file>' if auth.token else ''}", flush=True)
        await stop.wait()
    finally:
        dashboard.close_zenoh()
        if runner is not None:
            for client in list(dashboard.hub.clients):
                await client.close()
            await runner.cleanup()
        session.close()

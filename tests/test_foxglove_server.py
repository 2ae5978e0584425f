"""`teleopd foxglove` end to end: a raw foxglove.sdk.v1 WebSocket client sees the channels and a depth frame."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import threading
import time

import aiohttp
import pytest

from teleopd import messages

from .conftest import ROOT, client_session, free_port, stop_process
from .frames import depth, skeleton
from .test_daemon import RUNTIME_ONLY

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server -> client binary opcode: subscription id (u32), log time (u64), payload


async def watch(url: str, want: set[str], seconds: float) -> tuple[dict, bytes]:
    """Connect, collect advertised channels until `want` are all there, subscribe to depth, return one frame."""
    channels: dict[str, dict] = {}
    async with aiohttp.ClientSession() as http:
        async with http.ws_connect(url, protocols=[SUBPROTOCOL], timeout=aiohttp.ClientWSTimeout(ws_close=5)) as ws:
            assert ws.protocol == SUBPROTOCOL
            subscribed = False
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                try:
                    msg = await ws.receive(timeout=max(0.1, deadline - time.monotonic()))
                except TimeoutError:
                    break
                if msg.type == aiohttp.WSMsgType.TEXT:
                    body = json.loads(msg.data)
                    if body["op"] == "advertise":
                        channels.update({c["topic"]: c for c in body["channels"]})
                    if not subscribed and want <= set(channels):
                        await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": 7, "channelId": channels["/kinect0/depth"]["id"]}]}))
                        subscribed = True
                elif msg.type == aiohttp.WSMsgType.BINARY and msg.data[0] == MESSAGE_DATA:
                    sub_id, log_time = struct.unpack_from("<IQ", msg.data, 1)
                    assert sub_id == 7 and log_time > 0
                    return channels, bytes(msg.data[13:])
                elif msg.type in (aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                    break
    raise AssertionError(f"no depth frame; channels seen: {sorted(channels)}")


async def upgrade_status(url: str, origin: str | None = None) -> int:
    """The HTTP status of a WebSocket upgrade (101 when accepted)."""
    async with aiohttp.ClientSession() as http:
        try:
            async with http.ws_connect(url, protocols=[SUBPROTOCOL], headers={"Origin": origin} if origin else None):
                return 101
        except aiohttp.WSServerHandshakeError as e:
            return e.status


def wait_listening(port: int, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "teleopd foxglove exited"
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"nothing listens on {port}")


@pytest.mark.slow
def test_tokenless_loopback_refuses_foreign_origins(tmp_path):
    """Without a token, a page of another site cannot open the stream; Foxglove's app and native clients can."""
    port = free_port()
    fox = subprocess.Popen([sys.executable, "-m", "teleopd", "foxglove", "--port", str(port), "-e",
                            f"tcp/127.0.0.1:{free_port()}"], cwd=ROOT, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        wait_listening(port, fox)
        url = f"ws://127.0.0.1:{port}/"
        assert asyncio.run(upgrade_status(url, "https://evil.example")) == 403
        assert asyncio.run(upgrade_status(url, "https://app.foxglove.dev")) == 101
        assert asyncio.run(upgrade_status(url)) == 101
    finally:
        stop_process(fox)


def test_public_bind_without_token_is_refused():
    """`teleopd foxglove --host 0.0.0.0` without --token-file (or --insecure-public) exits naming the reason."""
    run = subprocess.run([sys.executable, "-m", "teleopd", "foxglove", "--host", "0.0.0.0", "--port", "0"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "without a token" in run.stderr


@pytest.mark.slow
def test_websocket_client_sees_channels_and_a_depth_frame(daemon, tmp_path):
    """Depth (RawImage), skeleton (SceneUpdate), the arm (model + /tf from JointCommands) and JSON channels."""
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    port = free_port()
    token_file = tmp_path / "token"
    token_file.write_text("t0ken-for-the-foxglove-test\n")
    token_file.chmod(0o600)
    log = open(tmp_path / "foxglove.log", "w")
    fox = subprocess.Popen([sys.executable, "-m", "teleopd", "foxglove", "--port", str(port), "-e", d.endpoint,
                            "--token-file", str(token_file)], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    stop = threading.Event()
    frame = messages.decode(messages.encode(depth(1)))

    def publish():
        seq = 1
        while not stop.is_set():
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
            seq += 1
            time.sleep(1 / 15)

    try:
        d.wait_ready(s)
        pub = threading.Thread(target=publish, daemon=True)
        pub.start()
        want = {"/kinect0/depth", "/kinect0/camera_info", "/kinect0/skeleton", "/arm0/model", "/tf",
                "/arm0/joint_states", "/arm0/joint_command", "/teleopd0/status"}
        wait_listening(port, fox)
        assert asyncio.run(upgrade_status(f"ws://127.0.0.1:{port}/")) == 401  # no token: refused
        channels, payload = asyncio.run(watch(f"ws://127.0.0.1:{port}/?token=t0ken-for-the-foxglove-test", want, 60.0))
    finally:
        stop.set()
        stop_process(fox)
        log.close()
        s.close()
    assert channels["/kinect0/depth"]["schemaName"] == "foxglove.RawImage"
    assert channels["/kinect0/depth"]["encoding"] == "protobuf"
    assert channels["/kinect0/skeleton"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/arm0/model"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert channels["/teleopd0/status"]["schemaName"] == "teleop.Status"
    assert channels["/teleopd0/status"]["encoding"] == "json"
    # The RawImage protobuf carries the 16UC1 pixels unchanged (every frame of frames.depth has the same image).
    assert b"16UC1" in payload and frame["depth"].astype("<u2").tobytes() in payload

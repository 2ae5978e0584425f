"""Small Zenoh nodes the multi-host test runs inside network namespaces (`python -m tests.netns_nodes ...`).

sensor ENDPOINT [SENSOR_ID]: a sensor host publishing SkeletonFrames at 30 Hz (a user moving the right hand).
observe ENDPOINT: a dashboard host printing one JSON line per JointCommand / GripperCommand / Status received.
Both are clients of the router at ENDPOINT, stop on SIGTERM and always close their session.

With an identity (a client config from tools/make_cell.py, connecting to ENDPOINT instead of its own):
publish ENDPOINT CONFIG TAG KEY...: put 20 messages tagged TAG on each KEY (a well-formed message where the
  key has a teleop schema, tagged through seq; "tag:<TAG>" bytes elsewhere), then exit; prints "refused" if
  the session cannot open.
listen ENDPOINT CONFIG KEYEXPR...: one JSON line {"kind": "sample", "key", "tag"} per sample received.
web URL TOKEN: a browser's requests to a dashboard at URL, without, with a wrong and with the token (header,
  query, WebSocket); prints one JSON line {"kind": "web", "probe", "status"[, "views"]} per request.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time

import zenoh

from teleopd import messages

from .frames import STANDING, skeleton


def _session(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def sensor(endpoint: str, stop: threading.Event, sensor_id: str = "kinect0") -> None:
    session = _session(endpoint)
    try:
        pub = session.declare_publisher(f"teleop/sensor/{sensor_id}/skeleton",
                                        encoding=zenoh.Encoding(messages.encoding("teleop.SkeletonFrame")))
        seq, t0 = 0, time.monotonic()
        while not stop.wait(1 / 30):
            seq += 1
            t = time.monotonic() - t0
            joints = dict(STANDING)
            x, y, z = STANDING["hand_right"]
            joints["hand_right"] = (x + 0.05 * math.sin(t), y + 0.05 * math.cos(t), z)
            pub.put(messages.encode(skeleton(seq, joints, sensor_id=sensor_id)))
        pub.undeclare()
    finally:
        session.close()


def observe(endpoint: str, stop: threading.Event, _unused: str = "") -> None:
    session = _session(endpoint)
    lock = threading.Lock()

    def emit(kind: str, body: dict) -> None:
        line = json.dumps({"t": time.monotonic(), "kind": kind, **body})
        with lock:
            print(line, flush=True)

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            msg = messages.decode(sample.payload.to_bytes())
        except messages.MessageError as e:
            emit("invalid", {"error": str(e)})
            return
        if msg["schema"] == "teleop.JointCommand":
            emit("joints", {"robot_id": msg["robot_id"], "state": msg["state"], "seq": msg["seq"],
                            "source_seq": msg["source"]["seq"]})
        elif msg["schema"] == "teleop.GripperCommand":
            emit("gripper", {"robot_id": msg["robot_id"], "command": msg["command"], "state": msg.get("state")})
        elif msg["schema"] == "teleop.Status":
            for b in msg["bindings"]:  # one line per binding
                emit("status", {"robot_id": b["robot_id"], "skeletons_in": b["skeletons_in"],
                                "processed": b["frames_processed"], "input_age_ms": b["input_age_ms"],
                                "state": b.get("state"), "last_seq": b["last_seq"]})

    try:
        subs = [session.declare_subscriber(k, on_sample) for k in
                ("teleop/robot/*/joints", "teleop/robot/*/gripper", "teleop/daemon/*/status")]
        emit("ready", {})
        stop.wait()
        for s in subs:
            s.undeclare()
    finally:
        session.close()


def _identified(endpoint: str, config: str) -> zenoh.Session:
    conf = zenoh.Config.from_file(config)
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/timeout_ms", "3000")
    conf.insert_json5("connect/exit_on_failure", "true")
    return zenoh.open(conf)


def _tagged(key: str, tag: int, i: int) -> bytes:
    seq = tag * 1000 + i
    parts = key.split("/")
    if key.endswith("/skeleton"):
        return messages.encode(skeleton(seq, sensor_id=parts[-2]))
    if key.endswith("/joints"):
        return messages.encode(messages.make(
            "teleop.JointCommand", robot_id=parts[-2], seq=seq, stamp_ns=time.time_ns(),
            source={"sensor_id": "kinect0", "seq": seq, "stamp_ns": time.time_ns()}, names=["joint_1"],
            positions=[0.1], velocities=[0.0], target=[0.3, 0.0, 0.3], reachable=True, ik_error_m=0.0,
            mode="direct", state="tracking"))
    return f"tag:{tag}".encode()


def _tag_of(payload: bytes) -> int | None:
    if payload.startswith(b"tag:"):
        return int(payload[4:])
    try:
        msg = messages.decode(payload)
    except messages.MessageError:
        return None
    return (msg["source"]["seq"] if "source" in msg else msg["seq"]) // 1000


def publish(endpoint: str, stop: threading.Event, config: str, tag: str, *keys: str) -> None:
    try:
        session = _identified(endpoint, config)
    except zenoh.ZError as e:
        print(json.dumps({"kind": "refused", "error": str(e)}), flush=True)
        return
    try:
        stop.wait(1.0)  # learn the router's subscriptions first (a put nobody is known to read is not sent)
        for i in range(20):
            for key in keys:
                session.put(key, _tagged(key, int(tag), i))
            stop.wait(0.02)
        stop.wait(0.5)
        print(json.dumps({"kind": "sent", "tag": int(tag), "keys": list(keys)}), flush=True)
    finally:
        session.close()


def listen(endpoint: str, stop: threading.Event, config: str, *keyexprs: str) -> None:
    session = _identified(endpoint, config)
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        line = json.dumps({"kind": "sample", "key": str(sample.key_expr), "tag": _tag_of(sample.payload.to_bytes())})
        with lock:
            print(line, flush=True)

    try:
        subs = [session.declare_subscriber(k, on_sample) for k in keyexprs]
        print(json.dumps({"kind": "ready"}), flush=True)
        stop.wait()
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()


def web(url: str, stop: threading.Event, token: str) -> None:
    import asyncio

    import aiohttp

    async def probes() -> None:
        ws_url = url.replace("http", "ws", 1) + "ws"
        async with aiohttp.ClientSession() as http:
            for probe, kw in (("no token", {}), ("wrong token", {"params": {"token": "x" * len(token)}}),
                              ("bearer", {"headers": {"Authorization": f"Bearer {token}"}}),
                              ("query", {"params": {"token": token}})):
                async with http.get(url, **kw) as r:
                    print(json.dumps({"kind": "web", "probe": probe, "status": r.status}), flush=True)
            for probe, target in (("ws no token", ws_url), ("ws token", f"{ws_url}?token={token}")):
                try:
                    async with http.ws_connect(target) as ws:
                        views: set[str] = set()
                        deadline = time.monotonic() + 15
                        while "skeleton" not in views and time.monotonic() < deadline:
                            views.add((await ws.receive_json(timeout=15))["kind"])
                        print(json.dumps({"kind": "web", "probe": probe, "status": 101, "views": sorted(views)}),
                              flush=True)
                except aiohttp.WSServerHandshakeError as e:
                    print(json.dumps({"kind": "web", "probe": probe, "status": e.status}), flush=True)

    asyncio.run(probes())


def main() -> int:
    role, endpoint, *rest = sys.argv[1:]
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    {"sensor": sensor, "observe": observe, "publish": publish, "listen": listen,
     "web": web}[role](endpoint, stop, *rest)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

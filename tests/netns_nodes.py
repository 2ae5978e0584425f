"""Small Zenoh nodes the multi-host test runs inside network namespaces (`python -m tests.netns_nodes ...`).

sensor ENDPOINT [SENSOR_ID]: a sensor host publishing SkeletonFrames at 30 Hz (a user moving the right hand).
observe ENDPOINT: a dashboard host printing one JSON line per JointCommand / GripperCommand / Status received.
Both are clients of the router at ENDPOINT, stop on SIGTERM and always close their session.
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


def main() -> int:
    role, endpoint, *rest = sys.argv[1:]
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    {"sensor": sensor, "observe": observe}[role](endpoint, stop, *rest)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

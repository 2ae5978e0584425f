"""Small Zenoh nodes the multi-host test runs inside network namespaces (`python -m tests.netns_nodes ...`).

sensor ENDPOINT:  a sensor host publishing SkeletonFrames at 30 Hz (a standing user moving the right hand).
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


def sensor(endpoint: str, stop: threading.Event) -> None:
    session = _session(endpoint)
    try:
        pub = session.declare_publisher("teleop/sensor/kinect0/skeleton",
                                        encoding=zenoh.Encoding(messages.encoding("teleop.SkeletonFrame")))
        seq, t0 = 0, time.monotonic()
        while not stop.wait(1 / 30):
            seq += 1
            t = time.monotonic() - t0
            joints = dict(STANDING)
            x, y, z = STANDING["hand_right"]
            joints["hand_right"] = (x + 0.05 * math.sin(t), y + 0.05 * math.cos(t), z)
            pub.put(messages.encode(skeleton(seq, joints)))
        pub.undeclare()
    finally:
        session.close()


def observe(endpoint: str, stop: threading.Event) -> None:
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
            emit("joints", {"state": msg["state"], "seq": msg["seq"], "source_seq": msg["source"]["seq"]})
        elif msg["schema"] == "teleop.GripperCommand":
            emit("gripper", {"command": msg["command"], "state": msg.get("state")})
        elif msg["schema"] == "teleop.Status":
            b = msg["bindings"][0]
            emit("status", {"skeletons_in": b["skeletons_in"], "processed": b["frames_processed"],
                            "input_age_ms": b["input_age_ms"], "state": b.get("state"), "last_seq": b["last_seq"]})

    try:
        subs = [session.declare_subscriber(k, on_sample) for k in
                ("teleop/robot/arm0/joints", "teleop/robot/arm0/gripper", "teleop/daemon/*/status")]
        emit("ready", {})
        stop.wait()
        for s in subs:
            s.undeclare()
    finally:
        session.close()


def main() -> int:
    role, endpoint = sys.argv[1], sys.argv[2]
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    {"sensor": sensor, "observe": observe}[role](endpoint, stop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

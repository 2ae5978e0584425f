"""The real daemon over real Zenoh: ingest, validation counters, Status, config, liveliness, shutdown."""

from __future__ import annotations

import json
import time

import msgpack

from teleopd import messages

from .conftest import client_session, query_one
from .frames import depth, skeleton

# These tests are about the runtime, not the models: the hand and gesture stages stay off.
RUNTIME_ONLY = """
[[bindings]]
[bindings.hand]
enabled = false
[bindings.gesture]
enabled = false
"""


def wait_status(session, predicate, timeout=30.0):
    deadline = time.monotonic() + timeout
    status = None
    while time.monotonic() < deadline:
        status = query_one(session, "teleop/daemon/teleopd0/status")
        if predicate(status):
            return status
        time.sleep(0.2)
    raise AssertionError(f"status never satisfied the condition; last: {status}")


def test_ingest_status_config_and_clean_shutdown(daemon):
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        statuses = []
        sub = s.declare_subscriber("teleop/daemon/teleopd0/status",
                                   lambda sample: statuses.append(messages.decode(sample.payload.to_bytes())))
        for seq in range(1, 21):
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
            time.sleep(0.033)
        status = wait_status(s, lambda st: st["counters"]["frames_processed"] >= 1
                             and st["bindings"][0]["skeletons_in"] == 20)
        b = status["bindings"][0]
        assert b["depth_in"] == 20
        assert b["frames_processed"] + b["frames_overwritten"] == 20  # latest-value policy loses nothing silently
        assert status["counters"]["decode_errors_total"] == 0
        assert b["last_seq"] == 20
        # The config queryable serves the effective config as JSON.
        reply = next(r for r in s.get("teleop/daemon/teleopd0/config", timeout=5.0) if r.ok is not None)
        config = json.loads(reply.ok.payload.to_bytes())
        assert config["bindings"][0]["sensor_id"] == "kinect0" and config["bindings"][0]["robot_id"] == "arm0"
        time.sleep(1.5)
        assert statuses, "Status is published periodically"
        assert statuses[-1]["daemon_id"] == "teleopd0"
        sub.undeclare()
        # SIGTERM: clean exit, liveliness token gone.
        elapsed = d.stop()
        assert d.proc.returncode == 0, d.log.read_text()
        print(f"shutdown took {elapsed:.3f} s")
        assert not [r for r in s.liveliness().get("teleop/daemon/teleopd0", timeout=1.0) if r.ok is not None]
    finally:
        s.close()


BAD_PAYLOADS = {
    "not_msgpack": b"\xc1\xc1\xc1 garbage",
    "not_a_map": msgpack.packb([1, 2, 3]),
    "version": messages.encode({**skeleton(1), "v": 2}),
    "schema": messages.encode({**skeleton(1), "schema": "teleop.Nope"}),
    "type": messages.encode({**skeleton(1), "seq": "one"}),
    "nan": messages.encode({**skeleton(1), "bodies": [{"body_id": 1, "joints": {
        **skeleton(1)["bodies"][0]["joints"], "hand_right": [float("nan"), 0.0, 1.0]}}]}),
    "missing": messages.encode({k: v for k, v in skeleton(1).items() if k != "bodies"}),
}


def test_malformed_input_is_counted_and_survived(daemon):
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        for payload in BAD_PAYLOADS.values():
            s.put("teleop/sensor/kinect0/skeleton", payload)
        huge = depth(1)
        huge.update(width=4097, height=4097)
        s.put("teleop/sensor/kinect0/depth", messages.encode(huge))  # "range": dims capped before allocating
        truncated = depth(2)
        truncated["data"] = truncated["data"][:-2]
        s.put("teleop/sensor/kinect0/depth", messages.encode(truncated))  # "size"
        s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(3)))  # a valid frame after the bad ones
        status = wait_status(s, lambda st: st["counters"]["decode_errors_total"] >= len(BAD_PAYLOADS) + 2
                             and st["counters"]["frames_processed"] >= 1)
        errors = status["counters"]["decode_errors"]
        for kind in BAD_PAYLOADS:
            assert errors.get(kind, 0) >= 1, (kind, errors)
        assert errors["size"] >= 1 and errors["range"] >= 1
        assert status["bindings"][0]["last_seq"] == 3
        assert d.proc.poll() is None
    finally:
        s.close()

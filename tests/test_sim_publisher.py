"""`teleopd sim` over real Zenoh on loopback: every message decodes and validates against its schema."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import numpy as np
import zenoh

from teleopd import messages
from teleopd.loopback import free_port

ROOT = Path(__file__).resolve().parents[1]


def _validator(name: str):
    schema = json.loads((ROOT / "schemas" / f"{name}.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _jsonable(msg: dict) -> dict:
    return {k: ("<bin>" if isinstance(v, bytes) else v) for k, v in msg.items()}


def test_sim_publishes_valid_depth_skeleton_and_truth_over_zenoh():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # The publisher starts (and listens) before this process opens any Zenoh session.
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleopd", "sim", "--scenario", "dropouts", "--seed", "3", "--seconds", "6",
         "-m", "peer", "-l", endpoint],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    got: list[tuple[str, str, bytes]] = []
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        with lock:
            got.append((str(s.key_expr), str(s.encoding), s.payload.to_bytes()))

    session = None
    try:
        deadline = time.monotonic() + 20
        while session is None:
            try:
                session = zenoh.open(conf)
            except zenoh.ZError:
                assert time.monotonic() < deadline, "could not connect to the simulator"
                time.sleep(0.2)
        sub = session.declare_subscriber("teleop/sensor/kinect0/**", on_sample)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out
        time.sleep(0.3)
        sub.undeclare()
    finally:
        if proc.poll() is None:
            proc.kill()
        if session is not None:
            session.close()

    validators = {n: _validator(n) for n in ("DepthFrame", "SkeletonFrame", "GroundTruth")}
    by_kind: dict[str, dict[int, dict]] = {"depth": {}, "skeleton": {}, "truth": {}}
    names = {"depth": "DepthFrame", "skeleton": "SkeletonFrame", "truth": "GroundTruth"}
    for key, enc, payload in got:
        kind = key.rsplit("/", 1)[1]
        name = names[kind]
        assert enc == messages.encoding(f"teleop.{name}")
        raw = messages.msgpack.unpackb(payload, raw=False)
        validators[name].validate(_jsonable(raw))
        msg = messages.decode(payload, expect=f"teleop.{name}")
        msg.setdefault("dropout", raw.get("dropout"))  # the sim's extra truth field, kept if decode drops it
        by_kind[kind][msg["seq"]] = msg
    depth, skel, truth = by_kind["depth"], by_kind["skeleton"], by_kind["truth"]
    assert len(truth) > 60, f"only {len(truth)} frames arrived"
    assert set(depth) == set(skel) and set(depth) <= set(truth)
    for seq, d in depth.items():
        assert d["width"] == 640 and d["height"] == 480
        assert d["stamp_ns"] == skel[seq]["stamp_ns"] == truth[seq]["stamp_ns"]
    # The dropouts scenario really drops: skipped seqs, zero depth frames or lost bodies, all marked.
    first = min(depth)  # ignore what was published before the subscription was in place
    skipped = {s for s in truth if s > first} - set(depth)
    assert all(truth[s]["dropout"] for s in skipped)
    assert any(t["dropout"] for t in truth.values())
    ok = [s for s in depth if not truth[s]["dropout"]]
    assert ok and all(np.count_nonzero(depth[s]["depth"]) > 10000 for s in ok)
    # Truth agrees with the skeleton stream: the reported body id is the controlling user's.
    for s in ok:
        t = truth[s]
        ids = [b["body_id"] for b in skel[s]["bodies"]]
        assert (t["body_id"] in ids) if t["body_id"] >= 0 else True
        assert t["hand"] in ("open", "closed") and t["users"] == 1 and len(t["joints"]) == 20


def test_sim_exits_cleanly_on_sigterm():
    import signal

    proc = subprocess.Popen(
        [sys.executable, "-m", "teleopd", "sim", "--scenario", "mix", "-m", "peer", "-l", f"tcp/127.0.0.1:{free_port()}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        for line in proc.stdout:  # wait until it is publishing
            if "sim: scenario mix" in line:
                break
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out
        assert "published" in out
    finally:
        if proc.poll() is None:
            proc.kill()

"""`teleopd record` writes Foxglove channels (well-known schemas) beside the teleop ones; replay ignores them."""

from __future__ import annotations

import signal
import threading
import time

import pytest
from mcap.reader import make_reader

from teleopd import messages, recording
from teleopd.loopback import loopback_endpoint

from .conftest import client_session
from .frames import depth, skeleton
from .test_daemon import RUNTIME_ONLY
from .test_recording import ToolProcess, listening_session, wait_recorder_hears


@pytest.mark.slow
def test_recording_has_foxglove_schemas_and_replay_leaves_them_alone(daemon, tmp_path):
    """Depth, skeleton, arm model and transforms in Foxglove schemas; a replay republishes the teleop keys only."""
    d = daemon(RUNTIME_ONLY)
    s = client_session(d.endpoint)
    path = tmp_path / "fox.mcap"
    frame = messages.decode(messages.encode(depth(1)))
    try:
        d.wait_ready(s)
        rec = ToolProcess("record", str(path), "-e", d.endpoint, "--progress-s", "0.1")
        wait_recorder_hears(rec, s)
        for seq in range(1, 46):
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
            time.sleep(1 / 30)
        time.sleep(1.5)  # the URDF reply and the last commands reach the recorder
        assert rec.stop(signal.SIGINT) == 0, rec.lines
    finally:
        s.close()
        d.stop()

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        # Every Foxglove channel carries its schema (teleop channels of raw payloads may have none: schema 0).
        fox = {c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding, c.message_encoding)
               for c in summary.channels.values() if c.metadata.get("derived") == "foxglove"}
        assert fox["/kinect0/depth"] == ("foxglove.RawImage", "protobuf", "protobuf")
        assert fox["/kinect0/camera_info"] == ("foxglove.CameraCalibration", "protobuf", "protobuf")
        assert fox["/kinect0/skeleton"] == ("foxglove.SceneUpdate", "protobuf", "protobuf")
        assert fox["/arm0/model"] == ("foxglove.SceneUpdate", "protobuf", "protobuf")  # from the daemon's URDF
        assert fox["/tf"] == ("foxglove.FrameTransforms", "protobuf", "protobuf")
        assert fox["/arm0/joint_states"] == ("foxglove.JointStates", "protobuf", "protobuf")
        assert fox["/arm0/joint_command"] == ("teleop.JointCommand", "jsonschema", "json")
        images = [m.data for _, c, m in reader.iter_messages(topics=["/kinect0/depth"])]
        assert len(images) >= 40 and frame["depth"].astype("<u2").tobytes() in images[0]

    teleop_keys = set(recording.channels_of(path))
    assert teleop_keys and not any(k.startswith("/") for k in teleop_keys)
    endpoint = loopback_endpoint()
    listener = listening_session(endpoint)
    got: set[str] = set()
    lock = threading.Lock()

    def on_sample(sample):
        with lock:
            got.add(str(sample.key_expr))

    sub = listener.declare_subscriber("**", on_sample)
    try:
        rep = ToolProcess("replay", str(path), "--rate", "0", "-e", endpoint, "--wait", "1")
        assert rep.proc.wait(timeout=120) == 0, rep.lines
    finally:
        sub.undeclare()
        listener.close()
    assert any(line.startswith("replayed ") and line.endswith(f"on {len(teleop_keys)} keys") for line in rep.lines)
    assert got <= teleop_keys and "teleop/sensor/kinect0/depth" in got

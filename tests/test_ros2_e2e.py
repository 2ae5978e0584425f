"""ROS 2 topics of a real daemon over Zenoh on loopback: rmw_zenoh keys, attachment, liveliness; bridge keys."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from teleopd import messages
from teleopd.ros2 import ROS_TYPES, Attachment, decode_joint_state
from teleopd.ros2.names import entity_gid
from teleopd.sim.stick import skeleton

from .conftest import client_session
from .test_daemon import RUNTIME_ONLY

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)

JS = ROS_TYPES["joint_commands"]
JOINTS_KEY = f"0/teleop/arm0/joint_commands/{JS.dds_name}/{JS.hash}"


class Samples:
    """Every sample on a key expression, with its attachment."""

    def __init__(self, session: zenoh.Session, keyexpr: str):
        self.items: list[tuple[str, bytes, bytes | None]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keyexpr, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        with self._lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes(), attachment))

    def snapshot(self):
        with self._lock:
            return list(self.items)


def stream(session: zenoh.Session, frames: int) -> None:
    for seq in range(1, frames + 1):
        session.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
        time.sleep(1 / 30)


def tokens(session: zenoh.Session) -> list[str]:
    return [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok is not None]


def test_rmw_zenoh_topics_attachment_and_liveliness(daemon):
    """JointState on rmw_zenoh's key for every JointCommand, with the attachment; node and publisher tokens."""
    d = daemon(RUNTIME_ONLY + "\n[ros2]\nenabled = true\n")
    s = client_session(d.endpoint)
    events: list[tuple[str, str]] = []  # (kind, token) as a liveliness subscriber sees them
    watcher = s.liveliness().declare_subscriber(
        "@ros2_lv/0/**", lambda sample: events.append((str(sample.kind), str(sample.key_expr))), history=True)
    try:
        d.wait_ready(s)
        ros = Samples(s, JOINTS_KEY)
        traj = Samples(s, "0/teleop/arm0/joint_trajectory/**")
        grip = Samples(s, "0/teleop/arm0/gripper/**")
        teleop = Samples(s, "teleop/robot/arm0/joints")
        live = tokens(s)
        stream(s, 45)
        time.sleep(0.5)
        daemon_zid = str(s.info.peers_zid()[0])

        node = f"@ros2_lv/0/{daemon_zid}/0/0/NN/%/%teleop/teleopd"
        assert node in live
        pubs = {t.split("/")[9]: t for t in live if "/MP/" in t}  # chunk 9: the mangled topic
        assert set(pubs) == {"%teleop%arm0%joint_commands", "%teleop%arm0%joint_trajectory", "%teleop%arm0%gripper",
                             "%teleop%kinect0%gesture"}
        assert pubs["%teleop%arm0%joint_commands"] == (
            f"@ros2_lv/0/{daemon_zid}/0/1/MP/%/%teleop/teleopd/%teleop%arm0%joint_commands/{JS.dds_name}/{JS.hash}"
            "/::,1:,:,:,,")

        commands = [messages.decode(p) for _, p, _ in teleop.snapshot()]
        states = ros.snapshot()
        assert len(commands) >= 30
        # One JointState for every JointCommand, over the span both subscribers were live for.
        state_stamps = [decode_joint_state(p)["stamp_ns"] for _, p, _ in states]
        command_stamps = [c["stamp_ns"] for c in commands]
        lo, hi = max(state_stamps[0], command_stamps[0]), min(state_stamps[-1], command_stamps[-1])
        assert [t for t in state_stamps if lo <= t <= hi] == [t for t in command_stamps if lo <= t <= hi]
        assert len([t for t in command_stamps if lo <= t <= hi]) >= 30
        by_stamp = {c["stamp_ns"]: c for c in commands}
        gid = entity_gid(pubs["%teleop%arm0%joint_commands"])
        seqs = []
        for _, payload, attachment in states:
            js = decode_joint_state(payload)
            if not lo <= js["stamp_ns"] <= hi:
                continue  # the teleop subscriber was not live yet (or any more) for this one
            cmd = by_stamp[js["stamp_ns"]]
            assert js["names"] == cmd["names"] and js["positions"] == cmd["positions"]
            att = Attachment.from_bytes(attachment)
            assert att.gid == gid
            assert abs(att.source_timestamp_ns - time.time_ns()) < 30e9
            seqs.append(att.sequence_number)
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # +1 per sample, from 1 at the first put
        traj_seqs = [Attachment.from_bytes(a).sequence_number for _, _, a in traj.snapshot()]
        assert traj_seqs == list(range(traj_seqs[0], traj_seqs[-1] + 1))
        assert len(grip.snapshot()) > 0

        status = messages.decode(next(iter(s.get("teleop/daemon/teleopd0/status", timeout=5))).ok.payload.to_bytes())
        ros2 = status["bindings"][0]["ros2"]
        assert ros2["published"]["joint_commands"] >= seqs[-1] and ros2["failed_total"] == 0
        # A JointTrajectory (and a gripper value) for every JointCommand: the daemon's own counts agree.
        assert ros2["published"]["joint_trajectory"] == ros2["published"]["joint_commands"]
        assert ros2["published"]["gripper"] == ros2["published"]["joint_commands"]
    finally:
        d.stop()
        gone = tokens(s)
        time.sleep(0.5)
        watcher.undeclare()
        s.close()
    assert not gone  # the tokens go with the daemon: `ros2 node list` forgets it
    # A liveliness subscriber saw the node and its four publishers appear, then disappear with the daemon.
    appeared = {k for kind, k in events if kind.endswith("PUT")}
    removed = {k for kind, k in events if kind.endswith("DELETE")}
    assert node in appeared and set(pubs.values()) <= appeared
    assert appeared == removed


def test_bridge_mode_plain_keys_without_attachment(daemon):
    """zenoh-bridge-ros2dds mode: <namespace>/<robot_id>/<leaf> keys, CDR payloads, no attachment, no tokens."""
    d = daemon(RUNTIME_ONLY + '\n[ros2]\nenabled = true\nmode = "bridge"\nnamespace = "ros"\n')
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s)
        ros = Samples(s, "ros/arm0/joint_commands")
        stream(s, 20)
        time.sleep(0.5)
        got = ros.snapshot()
        assert got and all(a is None for _, _, a in got)
        assert decode_joint_state(got[-1][1])["names"]
        assert tokens(s) == []
    finally:
        d.stop()
        s.close()

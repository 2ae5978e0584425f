"""Daemon memory: it maps no Zenoh shared-memory pool of its own, yet takes a local sensor's frames by shared memory."""

from __future__ import annotations

import time

import pytest

from teleopd import messages
from teleopd.sim.stick import depth, skeleton

from .conftest import client_session


def _zenoh_segments(pid: int | str) -> set[str]:
    return {line.split()[-1] for line in open(f"/proc/{pid}/maps").read().splitlines() if line.endswith(".zenoh")}


@pytest.mark.slow
def test_daemon_receives_shared_memory_without_a_pool_of_its_own(daemon):
    """With eight bindings (a Status reply over Zenoh's 3 KB shared-memory threshold) and a sensor putting
    614 KB depth frames through shared memory, the only Zenoh segments the daemon maps are the sensor's."""
    bindings = "".join(f'[[bindings]]\nsensor_id = "kinect{i}"\nrobot_id = "arm{i}"\n' for i in range(8))
    d = daemon(bindings)
    s = client_session(d.endpoint)
    try:
        d.wait_ready(s, models=False)
        for seq in range(1, 31):
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
            time.sleep(1 / 30)
        replies = [r.ok.payload.to_bytes() for r in s.get("teleop/daemon/teleopd0/status", timeout=5.0)
                   if r.ok is not None]
        assert replies and len(replies[0]) > 3072, [len(r) for r in replies]  # big enough for the pool
        time.sleep(0.5)
        mine, theirs = _zenoh_segments("self"), _zenoh_segments(d.proc.pid)
    finally:
        s.close()
        d.stop()
    assert mine, "the sensor session sent its depth frames without shared memory"
    assert theirs and theirs <= mine, (sorted(mine), sorted(theirs))

"""The piper driver on python-can's virtual bus: the CAN frames it sends, and the feedback frames it reads.

The arm's side is played by this test with frames packed by hand from the Piper CAN protocol (big-endian
fields, joint angles in 0.001°), independently of piper-sdk's own encoder.
"""

from __future__ import annotations

import math
import struct
import threading
import time
import uuid

import numpy as np
import pytest

can = pytest.importorskip("can")
pytest.importorskip("piper_sdk")

from teleopd.robothost.piper import PiperDriver  # noqa: E402

ENABLED = 1 << 6  # driver_enable_status bit of the low-speed feedback's status byte


class FakeArm:
    """The arm's side of the bus: answers with feedback frames at 200 Hz and records every frame received."""

    def __init__(self, channel: str, joints_mdeg=(0, 0, 0, 0, 0, 0)):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.joints_mdeg = list(joints_mdeg)
        self.arm_status = 0x00
        self.gripper_um = 35000
        self.received: list[can.Message] = []
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._send, daemon=True), threading.Thread(target=self._recv, daemon=True)]
        for t in self._threads:
            t.start()

    def frame(self, can_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def _send(self) -> None:
        while not self._stop.wait(0.005):
            j = self.joints_mdeg
            self.frame(0x2A1, struct.pack(">BBBBBBH", 0x01, self.arm_status, 0x01, 0, 0, 0, 0))
            for i, can_id in enumerate((0x2A5, 0x2A6, 0x2A7)):
                self.frame(can_id, struct.pack(">ii", j[2 * i], j[2 * i + 1]))
            for motor in range(6):  # speed 0.5 rad/s (0.001 rad/s units), current 1 A, position
                self.frame(0x251 + motor, struct.pack(">hHi", 500, 1000, 0))
                self.frame(0x261 + motor, struct.pack(">HhbBH", 240, 30, 30, ENABLED, 0))
            self.frame(0x2A8, struct.pack(">ihBB", self.gripper_um, 500, 0, 0))

    def _recv(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is not None:
                self.received.append(msg)

    def last(self, can_id: int) -> can.Message:
        frames = [m for m in list(self.received) if m.arbitration_id == can_id]
        assert frames, f"no frame 0x{can_id:03X} sent"
        return frames[-1]

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()
        self.bus.shutdown()


@pytest.fixture
def piper():
    channel = f"piper-{uuid.uuid4().hex}"  # piper-sdk keeps one interface per channel name: a fresh one per test
    arm = FakeArm(channel, joints_mdeg=(10000, 20000, -30000, 0, 15000, -45000))
    driver = PiperDriver(channel=channel, interface="virtual", enable_timeout_s=5.0)
    try:
        yield arm, driver
    finally:
        driver.close()
        arm.close()


def test_open_enables_all_motors_and_selects_can_joint_control(piper):
    """Opening sends the enable frame for all motors (0x471: motor 7, 0x02) and CAN control in MOVE J (0x151)."""
    arm, driver = piper
    driver.open()
    time.sleep(0.05)
    assert tuple(arm.last(0x471).data[:2]) == (0x07, 0x02)
    mode = arm.last(0x151).data
    assert (mode[0], mode[1], mode[2], mode[3]) == (0x01, 0x01, 100, 0x00)


def test_joint_command_frames_carry_millidegrees(piper):
    """A setpoint in radians goes out as 0x155-0x157, two big-endian int32 per frame in units of 0.001°."""
    arm, driver = piper
    driver.open()
    q = np.array([0.5, 1.0, -1.2, 0.3, -0.7, 1.5])
    driver.cycle(q, np.zeros(6), None, 0.005)
    time.sleep(0.05)
    sent = [struct.unpack(">ii", bytes(arm.last(can_id).data)) for can_id in (0x155, 0x156, 0x157)]
    expected = [round(math.degrees(x) * 1000) for x in q]
    assert [v for pair in sent for v in pair] == expected


def test_joint_command_is_clamped_to_the_piper_ranges(piper):
    """Targets outside the documented joint ranges are sent at the range's end (joint 2: 0..180°, joint 3: -170..0°)."""
    arm, driver = piper
    driver.open()
    driver.cycle(np.array([0.0, -0.5, 0.4, 0.0, 0.0, 0.0]), np.zeros(6), None, 0.005)
    time.sleep(0.05)
    j12 = struct.unpack(">ii", bytes(arm.last(0x155).data))
    j34 = struct.unpack(">ii", bytes(arm.last(0x156).data))
    assert j12[1] == 0 and j34[0] == 0


def test_gripper_opening_goes_out_in_micrometres(piper):
    """Gripper opening 0.5 of 70 mm: 0x159 carries 35000 (0.001 mm), the force and the enable code."""
    arm, driver = piper
    driver.open()
    driver.cycle(np.zeros(6), np.zeros(6), 0.5, 0.005)
    time.sleep(0.05)
    width, effort, code, zero = struct.unpack(">ihBB", bytes(arm.last(0x159).data))
    assert (width, effort, code, zero) == (35000, 1000, 0x01, 0x00)


def test_feedback_frames_become_the_measurement(piper):
    """Joint feedback in 0.001°, motor speed in 0.001 rad/s and the gripper width are read back in SI units."""
    arm, driver = piper
    driver.open()
    time.sleep(0.05)
    m = driver.read()
    assert m.state == "ok", m.message
    np.testing.assert_allclose(m.positions, np.radians([10, 20, -30, 0, 15, -45]), atol=1e-9)
    np.testing.assert_allclose(m.velocities, 0.5)
    assert m.efforts is not None and np.all(m.efforts > 0)
    assert m.gripper_width_m == pytest.approx(0.035) and m.gripper == pytest.approx(0.5)


def test_emergency_stop_and_lost_feedback_are_reported(piper):
    """arm_status 0x01 reads as estop; no joint feedback for longer than the timeout reads as disconnected."""
    arm, driver = piper
    driver.open()
    arm.arm_status = 0x01
    time.sleep(0.05)
    assert driver.read().state == "estop"
    arm.arm_status = 0x07  # collision
    time.sleep(0.05)
    m = driver.read()
    assert m.state == "fault" and "0x07" in m.message
    arm.close()
    time.sleep(0.2)
    assert driver.read().state == "disconnected"


def test_no_arm_on_the_bus_fails_to_open():
    """Without an arm answering, opening gives up after the enable timeout with a clear error."""
    from teleopd.robothost.driver import DriverError

    driver = PiperDriver(channel=f"piper-{uuid.uuid4().hex}", interface="virtual", enable_timeout_s=0.3)
    with pytest.raises(DriverError, match="not enabled"):
        driver.open()
    driver.close()

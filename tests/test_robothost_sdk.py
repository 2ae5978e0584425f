"""The ur and xarm drivers against the calls they must make into their SDKs.

Neither ur-rtde nor xarm-python-sdk ships a mock, and there is no URSim or xArm controller here, so each
driver runs against a recorder standing in for the SDK class. Every recorded call is bound to the real
SDK's signature (xarm: `inspect.signature`; ur-rtde, a compiled module: its pybind11 signature line), so
a call the real SDK would refuse fails the test. The UR servo loop runs in the real robot host, with the
JointCommand arriving over a real Zenoh session on loopback.
"""

from __future__ import annotations

import inspect
import threading
import time

import numpy as np
import pytest

from teleopd import keys, messages
from teleopd.bus import open_session
from teleopd.config import ZenohConfig
from teleopd.robothost.driver import DriverError
from teleopd.robothost.host import RobotHost

from .conftest import client_session, free_port, wait_for

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")
xarm_wrapper = pytest.importorskip("xarm.wrapper")


def pybind_arity(cls, name: str) -> tuple[int, int]:
    """(required, total) positional parameters (self excluded) of a pybind11 method, from its signature line."""
    first = getattr(cls, name).__doc__.splitlines()[0]
    params = first[first.index("(") + 1: first.rindex(") ->")].split(", ")[1:]
    return sum("=" not in p for p in params), len(params)


class Recorder:
    """Records calls; `arity` gives, per method, how many positional arguments the real SDK takes (min, max)."""

    def __init__(self, arity: dict[str, tuple[int, int]], returns: dict | None = None):
        self.calls: list[tuple[float, str, tuple]] = []
        self._arity, self._returns = arity, returns or {}
        self._lock = threading.Lock()

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._arity:
            raise AttributeError(f"the real SDK has no {name}")

        def call(*args):
            lo, hi = self._arity[name]
            assert lo <= len(args) <= hi, f"{name}{args}: the SDK takes {lo}..{hi} arguments"
            with self._lock:
                self.calls.append((time.monotonic(), name, args))
            value = self._returns.get(name)
            return value() if callable(value) else value

        return call

    def named(self, name: str) -> list[tuple[float, tuple]]:
        with self._lock:
            return [(t, a) for t, n, a in self.calls if n == name]


def ur_interfaces(q0: list[float]):
    control_methods = ["servoJ", "servoStop", "stopScript", "disconnect", "getJointTorques"]
    receive_methods = ["getActualQ", "getActualQd", "isConnected", "isEmergencyStopped", "isProtectiveStopped",
                       "getSafetyMode", "getRobotMode", "disconnect"]
    state = {"q": list(q0), "estop": False}
    made = {}

    def control(host, frequency):
        c = Recorder({m: pybind_arity(rtde_control.RTDEControlInterface, m) for m in control_methods},
                     {"getJointTorques": [0.1] * 6, "servoJ": True})
        made["control"] = (host, frequency, c)
        return c

    def receive(host, frequency):
        r = Recorder({m: pybind_arity(rtde_receive.RTDEReceiveInterface, m) for m in receive_methods},
                     {"getActualQ": lambda: state["q"], "getActualQd": [0.0] * 6, "isConnected": True,
                      "isEmergencyStopped": lambda: state["estop"], "isProtectiveStopped": False,
                      "getSafetyMode": 1, "getRobotMode": 7})
        made["receive"] = (host, frequency, r)
        return r

    # The constructors' own signatures: (hostname, frequency, ...).
    for cls in (rtde_control.RTDEControlInterface, rtde_receive.RTDEReceiveInterface):
        line = cls.__init__.__doc__.splitlines()[0]
        assert "hostname: str, frequency: float" in line, line
    return (control, receive), made, state


def test_ur_streams_servoj_at_the_servo_rate_with_lookahead_and_gain():
    """Through the robot host: one servoJ(q, 0, 0, 1/rate, lookahead, gain) per servo cycle, q = the command."""
    from teleopd.robothost.ur import URDriver

    q0 = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
    interfaces, made, _ = ur_interfaces(q0)
    driver = URDriver("192.0.2.10", rate_hz=250.0, lookahead_s=0.05, gain=500.0, interfaces=interfaces)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    host_session = open_session(ZenohConfig(listen=[endpoint]))
    host = RobotHost(host_session, "teleop", "ur0", driver)
    stop = threading.Event()
    thread = threading.Thread(target=host.run, args=(stop,), daemon=True)
    test_session = client_session(endpoint)
    try:
        thread.start()
        wait_for(lambda: "control" in made and made["control"][2].named("servoJ"), 10, "servoJ calls")
        target = [0.1, -1.5, 1.5, -1.6, -1.5, 0.2]
        cmd = messages.make("teleop.JointCommand", robot_id="ur0", seq=1, stamp_ns=time.time_ns(),
                            source={"sensor_id": "k", "seq": 1, "stamp_ns": 1}, names=driver.joint_names,
                            positions=target, velocities=[0.0] * 6, target=[0.3, 0.0, 0.3], reachable=True,
                            ik_error_m=0.0, mode="mirror", state="tracking")
        deadline = time.monotonic() + 1.5
        seq = 1
        while time.monotonic() < deadline:  # at 30 Hz, as the daemon sends
            cmd.update(seq=seq, stamp_ns=time.time_ns())
            test_session.put(keys.joints("teleop", "ur0"), messages.encode(cmd))
            seq += 1
            time.sleep(1 / 30)
    finally:
        stop.set()
        thread.join(timeout=5)
        host.close()
        test_session.close()
        host_session.close()
    assert made["control"][:2] == ("192.0.2.10", 250.0) and made["receive"][:2] == ("192.0.2.10", 250.0)
    calls = made["control"][2].named("servoJ")
    times = np.array([t for t, _ in calls])
    window = times[times > times[-1] - 1.0]
    # One servoJ per servo cycle, each with time = one period: the rate is the loop's. What rate a loop gets
    # depends on the machine (printed, not asserted: a shared 2-core test machine is no real-time host).
    print(f"servoJ: {len(window)} calls in the last second at --servo-rate 250; {host.late_cycles} of "
          f"{host.cycles} cycles late")
    assert len(calls) == host.cycles
    for _, (q, _speed, _acceleration, t, lookahead, gain) in calls:
        assert len(q) == 6 and all(isinstance(x, float) for x in q)
        assert (t, lookahead, gain) == (pytest.approx(1 / 250), 0.05, 500.0)
    np.testing.assert_allclose(calls[-1][1][0], target, atol=1e-9)  # ramped to the command, then held there
    # The stream starts where the arm measures itself and ramps to the command (the cap: test_robothost.py).
    np.testing.assert_allclose(calls[0][1][0], q0)
    assert sum(not np.allclose(a[0], target) for _, a in calls) > 1, "ramped over several cycles, not jumped"
    names = [n for _, n, _ in made["control"][2].calls]
    assert names[-2:] == ["stopScript", "disconnect"] and "servoStop" in names, "stops servoing on close"


def test_ur_reports_emergency_stop():
    """isEmergencyStopped() reads as RobotState state estop."""
    from teleopd.robothost.ur import URDriver

    interfaces, _, state = ur_interfaces([0.0] * 6)
    driver = URDriver("192.0.2.10", interfaces=interfaces)
    assert driver.open().state == "ok"
    state["estop"] = True
    m = driver.read()
    assert (m.state, m.message) == ("estop", "emergency stop")
    np.testing.assert_allclose(m.efforts, 0.1)


@pytest.mark.parametrize("kwargs, match", [({"rate_hz": 100.0}, "125 Hz"), ({"lookahead_s": 0.5}, "lookahead"),
                                           ({"gain": 50.0}, "gain")])
def test_ur_options_outside_the_servoj_ranges_are_refused(kwargs, match):
    """servoJ below 125 Hz, lookahead outside 0.03..0.2 s or gain outside 100..2000: a clear error at start."""
    from teleopd.robothost.ur import URDriver

    with pytest.raises(DriverError, match=match):
        URDriver("192.0.2.10", **kwargs)


class FakeXArm:
    """Stands in for xarm.wrapper.XArmAPI: every call is bound to the real method's signature, then recorded."""

    angles = [0.1, 0.2, -0.3, 0.0, 0.5, 0.0, 0.0]
    realtime_joint_speeds = [0.0] * 7
    joints_torque = [1.0] * 7
    connected = True
    error_code = 0
    state = 0
    mode = 1

    def __init__(self, port, is_radian=False):
        inspect.signature(xarm_wrapper.XArmAPI.__init__).bind(self, port, is_radian=is_radian)
        self.calls: list[tuple[str, tuple, dict]] = []

    def __getattr__(self, name: str):
        real = getattr(xarm_wrapper.XArmAPI, name)

        def call(*args, **kwargs):
            inspect.signature(real).bind(self, *args, **kwargs)
            self.calls.append((name, args, kwargs))
            return (0, 425) if name == "get_gripper_position" else 0

        return call


def test_xarm_enters_servo_mode_and_streams_set_servo_angle_j():
    """open: enable, mode 1, state 0; cycle: set_servo_angle_j in radians; gripper in 0..850, sent on change."""
    from teleopd.robothost.xarm import XArmDriver

    driver = XArmDriver("192.0.2.20", dof=6, api=FakeXArm)
    m = driver.open()
    arm = driver._arm
    names = [n for n, _, _ in arm.calls]
    assert names[:4] == ["clean_warn", "clean_error", "motion_enable", "set_mode"]
    assert ("set_mode", (1,), {}) in arm.calls and ("set_state", (), {"state": 0}) in arm.calls
    np.testing.assert_allclose(m.positions, [0.1, 0.2, -0.3, 0.0, 0.5, 0.0])
    q = np.array([0.3, 0.1, -0.5, 0.2, 0.4, -0.1])
    driver.cycle(q, np.zeros(6), 1.0, 0.01)
    driver.cycle(q, np.zeros(6), 1.0, 0.01)
    servo = [(a, k) for n, a, k in arm.calls if n == "set_servo_angle_j"]
    assert len(servo) == 2 and servo[0][0][0] == list(q) and servo[0][1] == {"is_radian": True}
    grip = [(a, k) for n, a, k in arm.calls if n == "set_gripper_position"]
    assert grip == [((850,), {"wait": False})], "a gripper request only when the target changes"
    assert driver.read().gripper == pytest.approx(0.5)
    driver.close()
    assert [n for n, _, _ in arm.calls][-2:] == ["set_state", "disconnect"]


def test_xarm_error_codes_map_to_driver_states():
    """Controller errors C1-C3 (emergency stop button / IO) read as estop, other errors as fault."""
    from teleopd.robothost.xarm import XArmDriver

    driver = XArmDriver("192.0.2.20", dof=6, gripper=False, api=FakeXArm)
    driver.open()
    driver._arm.error_code = 2
    assert driver.read().state == "estop"
    driver._arm.error_code = 22
    m = driver.read()
    assert m.state == "fault" and "C22" in m.message

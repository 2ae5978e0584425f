"""Semantic fuzzing of a live daemon: schema-valid sensor messages with adversarial values, over real Zenoh.

Hypothesis generates DepthFrame + SkeletonFrame pairs that all decode (so they pass the wire contract) but
carry absurd values: extreme finite floats, bodies behind the sensor, all joints in one point, zero-length
bones, scaled or far-away bodies, 16 bodies, extreme intrinsics, odd image sizes; a share of plain valid
frames keeps the arm tracking in between. Every command the daemon publishes is checked: finite, within
the URDF's position and velocity limits. At the end: 0 crashes, Status still answers, and with the bounds
on, Status counts exactly the rejections the in-process oracle (`teleopd.plausibility.check`) predicts.

    nice -n 10 .venv/bin/python tools/fuzz_semantic.py --messages 100000 [--bounds off] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import harness
from teleopd import loopback, messages, plausibility
from teleopd.config import PlausibilityConfig, RobotConfig
from teleopd.ik.model import Robot
from teleopd.sim.stick import INTRINSICS, STANDING

__all__ = ["CommandChecker", "Fuzzer", "frame_pairs"]

NAMES = messages.JOINT_NAMES
BASE = np.array([STANDING[n] for n in NAMES], dtype=np.float64)  # (20, 3), a standing adult at 2 m
PARENT = {c: p for p, c, _ in plausibility.BONES}
EXTREMES = [0.0, -0.0, 5e-324, -5e-324, 1e-300, 1e-12, 0.1, -0.1, 1.0, -1.0, 12.0, 1e6, -1e6, 1e12, -1e12,
            1e30, -1e30, 1e300, -1e300, 1.7976931348623157e308, -1.7976931348623157e308]

finite = st.one_of(st.sampled_from(EXTREMES), st.floats(allow_nan=False, allow_infinity=False),
                   st.floats(-20.0, 20.0))
positive = st.one_of(st.sampled_from([1e-3, 1e-2, 0.5, 1.0, 7.0, 425.0, 504.0, 580.0, 1e4, 1e12, 1e300,
                                      1.7976931348623157e308]),
                     st.floats(1e-3, 1e308, allow_nan=False, allow_infinity=False))


def _joints(points: np.ndarray) -> dict[str, list[float]]:
    return {n: [float(c) for c in p] for n, p in zip(NAMES, points, strict=True)}


@st.composite
def bodies(draw) -> dict[str, list[float]]:
    """One body, adversarial in one of several ways (or plain)."""
    kind = draw(st.sampled_from(["plain", "moved", "scaled", "one_point", "zero_bone", "one_joint", "random",
                                 "behind", "far"]))
    p = BASE.copy()
    with np.errstate(all="ignore"):  # scaling by 1e308 overflows to inf: clipped to the largest finite float below
        p = _adversarial(draw, kind, p)
        p = np.nan_to_num(p, nan=0.0, posinf=1.7976931348623157e308, neginf=-1.7976931348623157e308)
    return _joints(p)


def _adversarial(draw, kind: str, p: np.ndarray) -> np.ndarray:
    if kind == "moved":
        p = p + np.array([draw(finite), draw(finite), draw(finite)])
    elif kind == "scaled":
        p = p * draw(st.one_of(st.sampled_from([1e-6, 1e-3, 0.05, 0.5, 2.0, 1e3, 1e6, -1.0]), finite))
    elif kind == "one_point":
        p = np.tile([draw(finite), draw(finite), draw(finite)], (len(NAMES), 1))
    elif kind == "zero_bone":
        for child in draw(st.lists(st.sampled_from(sorted(PARENT)), min_size=1, max_size=6)):
            p[NAMES.index(child)] = p[NAMES.index(PARENT[child])]
    elif kind == "one_joint":
        p[draw(st.integers(0, len(NAMES) - 1))] = [draw(finite), draw(finite), draw(finite)]
    elif kind == "random":  # a few drawn values spread over all 60 coordinates by a drawn permutation seed
        values = np.array(draw(st.lists(finite, min_size=1, max_size=6)), dtype=np.float64)
        p = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).choice(values, size=(20, 3))
    elif kind == "behind":
        p[:, 2] = -p[:, 2] * draw(st.sampled_from([1.0, 1e3, 1e12]))
    elif kind == "far":
        p[:, 2] += draw(st.sampled_from([10.0, 11.0, 15.0, 1e4]))
    return p


@st.composite
def intrinsics(draw, width: int, height: int) -> dict[str, float]:
    if draw(st.booleans()):  # plausible for this size, so the hand and gesture crops run on odd images
        f = 0.9 * max(width, height)
        return {"fx": f, "fy": f, "cx": width / 2, "cy": height / 2}
    return {"fx": draw(positive), "fy": draw(positive), "cx": draw(finite), "cy": draw(finite)}


SIZES = [(640, 480), (848, 480), (640, 576), (1, 1), (2, 3), (3, 2), (7, 5), (64, 48), (4096, 1), (1, 4096),
         (4096, 2), (101, 99), (320, 240)]


@st.composite
def frame_pairs(draw, sensor_id: str = "kinect0") -> tuple[dict, dict]:
    """(DepthFrame, SkeletonFrame) dicts of one seq, schema-valid, values adversarial; the sender sets seq and stamp."""
    width, height = draw(st.sampled_from(SIZES))
    fill = draw(st.sampled_from([0, 1, 500, 1500, 2000, 3000, 65535]))
    depth = messages.depth_frame(sensor_id, 0, 0, np.full((height, width), fill, np.uint16),
                                 INTRINSICS if (width, height) == (640, 480) and draw(st.booleans())
                                 else draw(intrinsics(width, height)))
    drawn = draw(st.lists(bodies(), min_size=0, max_size=3))
    if drawn and draw(st.integers(0, 7)) == 7:  # a crowd: 16 bodies, the drawn ones side by side
        drawn = [{n: [x + 0.7 * (i - 8), y, z] for n, (x, y, z) in drawn[i % len(drawn)].items()} for i in range(16)]
    first = draw(st.sampled_from([0, 1, 2**31 - 16]))
    skeleton = messages.skeleton_frame(sensor_id, 0, 0, {first + i: b for i, b in enumerate(drawn)})
    return depth, skeleton


class CommandChecker:
    """Every JointCommand/GripperCommand received: it decodes, is finite, and is within the URDF's limits."""

    def __init__(self, sess: zenoh.Session, robot: Robot, velocity_scale: float = 1.0):
        self.lower, self.upper = robot.lower, robot.upper
        self.vmax = robot.velocity * velocity_scale
        self.names = list(robot.joint_names)
        self.checked: Counter[str] = Counter()
        self.violations: list[str] = []
        self._lock = threading.Lock()
        self._subs = [sess.declare_subscriber("teleop/robot/*/joints", self._on_joints),
                      sess.declare_subscriber("teleop/robot/*/gripper", self._on_gripper)]

    def _fail(self, why: str) -> None:
        with self._lock:
            if len(self.violations) < 100:
                self.violations.append(why)

    def _on_joints(self, sample: zenoh.Sample) -> None:
        try:
            c = messages.decode(sample.payload.to_bytes(), expect="teleop.JointCommand")
        except messages.MessageError as e:
            self._fail(f"JointCommand does not decode: {e}")
            return
        q, qd = np.array(c["positions"]), np.array(c["velocities"])
        with self._lock:
            self.checked["JointCommand"] += 1
        if c["names"] != self.names:
            self._fail(f"JointCommand seq {c['seq']}: names {c['names']}")
        elif not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and all(map(math.isfinite, c["target"]))):
            self._fail(f"JointCommand seq {c['seq']}: not finite")
        elif np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
            self._fail(f"JointCommand seq {c['seq']}: positions {q.tolist()} outside the limits")
        elif np.any(np.abs(qd) > self.vmax + 1e-9):
            self._fail(f"JointCommand seq {c['seq']}: velocities {qd.tolist()} beyond the limits")

    def _on_gripper(self, sample: zenoh.Sample) -> None:
        try:
            messages.decode(sample.payload.to_bytes(), expect="teleop.GripperCommand")
        except messages.MessageError as e:  # the decoder checks p_closed in [0, 1], command open/closed
            self._fail(f"GripperCommand does not decode: {e}")
            return
        with self._lock:
            self.checked["GripperCommand"] += 1

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


class Fuzzer:
    """Sends pairs to a live daemon, predicting each message's plausibility verdict."""

    def __init__(self, sess: zenoh.Session, bounds: PlausibilityConfig):
        self.sess = sess
        self.bounds = bounds
        self.seq = 0
        self.sent = 0
        self.expected: Counter[str] = Counter()  # implausible kind -> count the daemon must show
        self.skeletons_plausible = 0

    def verdict(self, msg: dict) -> tuple[bool, list[str]]:
        """(refused, the implausible kinds the daemon counts for it: the message's or its withheld bodies')."""
        try:
            withheld = plausibility.check(messages.decode(messages.encode(msg)), self.bounds)
        except plausibility.Implausible as e:
            return True, [e.kind]
        return False, [e.kind for e in withheld]

    def send(self, depth: dict, skeleton: dict) -> int:
        """Put one pair (seq and stamp filled in) with BLOCK, so nothing is dropped on the way; returns its seq."""
        self.seq += 1
        stamp = time.time_ns()
        for key, msg in (("depth", depth), ("skeleton", skeleton)):
            msg = {**msg, "seq": self.seq, "stamp_ns": stamp}
            refused, kinds = self.verdict(msg)
            self.expected.update(kinds)
            if not refused and key == "skeleton":
                self.skeletons_plausible += 1
            self.sess.put(f"teleop/sensor/{msg['sensor_id']}/{key}", messages.encode(msg),
                          congestion_control=zenoh.CongestionControl.BLOCK)
            self.sent += 1
        return self.seq

    def send_valid(self) -> int:
        return self.send(messages.depth_frame("kinect0", 0, 0, np.full((480, 640), 3000, np.uint16), INTRINSICS),
                         messages.skeleton_frame("kinect0", 0, 0, {1: STANDING}))


def run(n_messages: int, bounds_on: bool = True, valid_share: float = 0.1, seed: int = 0, log=print) -> dict:
    """Fuzz a fresh daemon (every stage on) with n_messages sensor messages; returns the totals and the verdict."""
    toml = "" if bounds_on else "[plausibility]\nenabled = false\n"
    daemon = harness.Daemon(toml)
    sess = loopback.open_session(connect=[daemon.endpoint])
    bounds = PlausibilityConfig(enabled=bounds_on)
    checker = CommandChecker(sess, Robot.from_config(RobotConfig()))
    fuzzer = Fuzzer(sess, bounds)
    status_misses = 0
    rng = np.random.default_rng(seed)
    t0 = time.monotonic()
    last_report = t0
    try:
        daemon.wait_ready(sess)

        @settings(max_examples=max(1, n_messages // 2), deadline=None, database=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(pair=frame_pairs())
        def fuzz(pair):
            nonlocal status_misses, last_report
            if fuzzer.sent >= n_messages or daemon.proc.poll() is not None:
                return
            fuzzer.send(*pair)
            if rng.random() < valid_share:
                fuzzer.send_valid()
            if time.monotonic() - last_report > 10.0:
                last_report = time.monotonic()
                try:
                    st_ = daemon.status(sess)
                    log(f"{fuzzer.sent} sent, {st_['counters']['implausible_total']} implausible, "
                        f"{st_['counters']['stage_errors_total']} stage errors, {sum(checker.checked.values())} "
                        f"commands checked, {len(checker.violations)} violations")
                except Exception:
                    status_misses += 1

        while fuzzer.sent < n_messages and daemon.proc.poll() is None:
            fuzz()  # each call draws up to max_examples pairs
        last = fuzzer.send_valid()
        status = _settled(daemon, sess, fuzzer, last)
        alive = daemon.proc.poll() is None
    finally:
        checker.close()
        sess.close()
        rc = daemon.stop() if daemon.proc.poll() is None else daemon.proc.returncode
    c = status["counters"] if status else {}
    b = status["bindings"][0] if status else {}
    result = {
        "messages": fuzzer.sent, "bounds": bounds_on, "seconds": round(time.monotonic() - t0, 1),
        "crashes": int(not alive), "exit_code": rc, "status_answers": status is not None,
        "status_misses_during_run": status_misses,
        "implausible_expected": dict(fuzzer.expected), "implausible_counted": c.get("implausible"),
        "decode_errors": c.get("decode_errors"), "stage_errors": b.get("stage_errors"),
        "binding_restarts": c.get("binding_restarts"), "frames_processed": c.get("frames_processed"),
        "commands_checked": dict(checker.checked), "command_violations": checker.violations,
    }
    result["pass"] = bool(alive and rc == 0 and status is not None and not checker.violations
                          and sum(checker.checked.values()) > 0 and not c.get("decode_errors")
                          and (not bounds_on or c.get("implausible") == dict(fuzzer.expected)))
    return result


def _settled(
    daemon: harness.Daemon, sess: zenoh.Session, fuzzer: Fuzzer, last: int, timeout: float = 60.0
) -> dict | None:
    """Status once the last (valid) frame is processed and every rejection counted; None if it never answers."""
    deadline = time.monotonic() + timeout
    status = None
    while time.monotonic() < deadline and daemon.proc.poll() is None:
        try:
            status = daemon.status(sess)
        except Exception:
            time.sleep(0.2)
            continue
        done = status["bindings"][0]["last_seq"] == last
        if done and (not fuzzer.bounds.enabled
                     or status["counters"]["implausible_total"] >= sum(fuzzer.expected.values())):
            return status
        time.sleep(0.2)
    return status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=100_000, help="sensor messages to send (depth + skeleton)")
    parser.add_argument("--bounds", choices=["on", "off"], default="on", help="[plausibility] enabled in the daemon")
    parser.add_argument("--valid-share", type=float, default=0.1, help="share of pairs followed by a valid pair")
    parser.add_argument("--json", type=Path, help="write the result here")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # stop the daemon on the way out
    result = run(args.messages, args.bounds == "on", args.valid_share, log=lambda s: print(s, flush=True))
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0 if result["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())

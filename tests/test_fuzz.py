"""Fuzzing the real daemon over real Zenoh: every bad payload on every input key is counted exactly, by kind,
the daemon never crashes, and the valid frame sent right after each bad one is still processed.

The oracle for the kind is `messages.decode` run here on the same bytes: the daemon must count exactly that
kind, exactly once, and nothing else. Puts use CongestionControl.BLOCK so Zenoh itself never drops a sample.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleopd import messages

from .conftest import DaemonProcess, client_session, query_one
from .frames import depth, skeleton
from .test_daemon import RUNTIME_ONLY

DEPTH_KEY = "teleop/sensor/kinect0/depth"
SKELETON_KEY = "teleop/sensor/kinect0/skeleton"
INPUTS = {DEPTH_KEY: "teleop.DepthFrame", SKELETON_KEY: "teleop.SkeletonFrame"}
FUZZ = settings(max_examples=60, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


class Harness:
    """One daemon for the module, a client session, and the bookkeeping of what was sent."""

    def __init__(self, tmp_path):
        # Decoding happens before any stage: the recognition stages are off to keep each probe cheap.
        self.daemon = DaemonProcess(tmp_path, RUNTIME_ONLY)
        self.session = client_session(self.daemon.endpoint)
        self.daemon.wait_ready(self.session)
        self.seq = 0
        self.commands: list[dict] = []
        self._sub = self.session.declare_subscriber(
            "teleop/robot/arm0/joints", lambda s: self.commands.append(messages.decode(s.payload.to_bytes())))

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def status(self) -> dict:
        return query_one(self.session, "teleop/daemon/teleopd0/status")

    def probe(self) -> int:
        """Send one valid depth+skeleton pair; return its seq."""
        self.seq += 1
        self.put(DEPTH_KEY, messages.encode(depth(self.seq)))
        self.put(SKELETON_KEY, messages.encode(skeleton(self.seq)))
        return self.seq

    def wait_processed(self, seq: int, errors_total: int, timeout: float = 30.0) -> dict:
        """Until Status shows `seq` processed and `errors_total` decode errors counted."""
        deadline = time.monotonic() + timeout
        while True:
            st = self.status()
            if st["bindings"][0]["last_seq"] == seq and st["counters"]["decode_errors_total"] >= errors_total:
                return st
            if time.monotonic() > deadline or self.daemon.proc.poll() is not None:
                raise AssertionError(f"seq {seq} / {errors_total} errors never seen; daemon "
                                     f"{'exited' if self.daemon.proc.poll() is not None else 'alive'}; last {st}")
            time.sleep(0.01)

    def send_bad_then_probe(self, key: str, payload: bytes) -> None:
        """The core property: exactly the oracle's kind is counted once, and the next valid frame flows."""
        expected = oracle(key, payload)
        before = self.status()["counters"]
        self.put(key, payload)
        seq = self.probe()
        after = self.wait_processed(seq, before["decode_errors_total"] + (expected is not None))["counters"]
        delta = Counter(after["decode_errors"]) - Counter(before["decode_errors"])
        assert delta == (Counter({expected: 1}) if expected else Counter()), (key, payload[:200], expected, delta)
        assert after["frames_processed"] > before["frames_processed"]
        self.wait_command(seq)

    def wait_command(self, seq: int, timeout: float = 30.0) -> dict:
        """The JointCommand answering frame `seq`: it arrives, finite, with the user tracked."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for cmd in reversed(self.commands[-50:]):
                if cmd["source"]["seq"] == seq and cmd["state"] == "tracking":
                    assert all(math.isfinite(x) for x in cmd["positions"] + cmd["velocities"])
                    return cmd
            time.sleep(0.005)
        raise AssertionError(f"no tracking JointCommand for seq {seq}; last {self.commands[-1:]}")

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()
        self.daemon.stop()


def oracle(key: str, payload: bytes) -> str | None:
    """The error kind the daemon must count for this payload on this key (None: it is valid)."""
    try:
        messages.decode(payload, expect=INPUTS[key])
    except messages.MessageError as e:
        return e.kind
    except Exception:  # a decoder bug (see test_decoder_raises_only_message_error): the bus counts it as "invalid"
        return "invalid"
    return None


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    h = Harness(tmp_path_factory.mktemp("fuzz"))
    yield h
    alive = h.daemon.proc.poll() is None
    h.close()
    assert alive, "the daemon died during fuzzing"


# --- strategies ---

keys = st.sampled_from(sorted(INPUTS))
scalars = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(),
                    st.text(max_size=20), st.binary(max_size=20))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                      max_leaves=8)


def valid_message(key: str, seq: int = 10**9) -> dict:
    # A small depth image (intrinsics to match, so it is plausible too): the decoder path is the same, and
    # thousands of them stay cheap.
    if key == DEPTH_KEY:
        import numpy as np

        return messages.depth_frame("kinect0", seq, time.time_ns(), np.full((8, 8), 1500, np.uint16),
                                    {"fx": 7.0, "fy": 7.0, "cx": 3.5, "cy": 3.5})
    return skeleton(seq)


def paths(msg, prefix=()):
    """Every (path) to a value in a message tree."""
    out = []
    if isinstance(msg, dict):
        for k, v in msg.items():
            out.append(prefix + (k,))
            out.extend(paths(v, prefix + (k,)))
    elif isinstance(msg, list):
        for i, v in enumerate(msg):
            out.append(prefix + (i,))
            out.extend(paths(v, prefix + (i,)))
    return out


def replaced(msg, path, value):
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(msg, dict):
        return {**msg, head: replaced(msg[head], rest, value)}
    out = list(msg)
    out[head] = replaced(msg[head], rest, value)
    return out


@st.composite
def wrong_types(draw):
    """A valid message with one value anywhere in its tree replaced by a random value (often of another type)."""
    key = draw(keys)
    msg = valid_message(key)
    path = draw(st.sampled_from(paths(msg)))
    return key, msgpack.packb(replaced(msg, path, draw(values)), use_bin_type=True)


@st.composite
def non_finite(draw):
    """NaN or ±inf in a joint coordinate, the intrinsics, or a stamp."""
    key = draw(keys)
    msg = valid_message(key)
    bad = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    numeric = [p for p in paths(msg) if isinstance(_get(msg, p), float) or p[-1] in ("seq", "stamp_ns")]
    return key, msgpack.packb(replaced(msg, draw(st.sampled_from(numeric)), bad), use_bin_type=True)


@st.composite
def truncated(draw):
    key = draw(keys)
    payload = messages.encode(valid_message(key))
    return key, payload[: draw(st.integers(0, len(payload) - 1))]


@st.composite
def huge_dimensions(draw):
    """Width/height beyond the cap, zero, negative, or not matching the data length."""
    msg = valid_message(DEPTH_KEY)
    dim = st.one_of(st.integers(4097, 2**64 - 1), st.integers(-(2**63), 0), st.integers(1, 4096))
    msg = {**msg, "width": draw(dim), "height": draw(dim)}
    return DEPTH_KEY, messages.encode(msg)


@st.composite
def versions(draw):
    key = draw(keys)
    v = draw(st.one_of(st.integers(-(2**63), 2**64 - 1).filter(lambda x: x != 1), st.floats(), st.text(max_size=4), st.none()))
    return key, messages.encode({**valid_message(key), "v": v})


def _get(msg, path):
    for p in path:
        msg = msg[p]
    return msg


# --- the properties ---


@FUZZ
@given(key=keys, payload=st.binary(max_size=4096))
def test_random_bytes(fuzz, key, payload):
    fuzz.send_bad_then_probe(key, payload)


@FUZZ
@given(case=wrong_types())
def test_valid_msgpack_with_wrong_types(fuzz, case):
    fuzz.send_bad_then_probe(*case)


@FUZZ
@given(case=non_finite())
def test_nan_and_inf(fuzz, case):
    fuzz.send_bad_then_probe(*case)


@FUZZ
@given(case=truncated())
def test_truncated(fuzz, case):
    fuzz.send_bad_then_probe(*case)


@FUZZ
@given(case=huge_dimensions())
def test_huge_dimensions(fuzz, case):
    fuzz.send_bad_then_probe(*case)


@FUZZ
@given(case=versions())
def test_unknown_versions(fuzz, case):
    fuzz.send_bad_then_probe(*case)


@pytest.mark.parametrize("key", sorted(INPUTS))
def test_crafted_payloads(fuzz, key):
    """Named edge cases with a known kind each (not just the oracle's word for it)."""
    other = DEPTH_KEY if key == SKELETON_KEY else SKELETON_KEY
    crafted = {
        "empty": (b"", "not_msgpack"),
        "not_a_map": (msgpack.packb([1, 2, 3]), "not_a_map"),
        "nil": (msgpack.packb(None), "not_a_map"),
        "schema": (messages.encode({**valid_message(key), "schema": "teleop.Nope"}), "schema"),
        "wrong_key": (messages.encode(valid_message(other)), "schema"),  # a valid frame on the other input key
        "version": (messages.encode({**valid_message(key), "v": 2}), "version"),
        "oversized": (b"\x00" * (messages.MAX_PAYLOAD + 1), "size"),  # refused before msgpack sees it
        "deep_nesting": (b"\x91" * 100_000 + b"\xc0", "not_msgpack"),  # nested arrays: msgpack's depth limit
        "huge_array_header": (b"\xdd\xff\xff\xff\xff", "not_msgpack"),  # claims 4G elements, has none
        "huge_bin_header": (b"\xc6\xff\xff\xff\xff", "not_msgpack"),  # claims a 4 GiB binary
    }
    for name, (payload, kind) in crafted.items():
        assert oracle(key, payload) == kind, name
        fuzz.send_bad_then_probe(key, payload)


def test_bad_skeleton_contents(fuzz):
    """Semantic errors inside a SkeletonFrame: too many bodies, a missing or unknown joint, a short vector."""
    base = skeleton(1)
    body = base["bodies"][0]
    cases = [
        ({**base, "bodies": [body] * (messages.MAX_BODIES + 1)}, "range"),
        ({**base, "bodies": [{**body, "joints": {k: v for k, v in body["joints"].items() if k != "head"}}]}, "missing"),
        ({**base, "bodies": [{**body, "joints": {**body["joints"], "tail": [0.0, 0.0, 1.0]}}]}, "range"),
        ({**base, "bodies": [{**body, "joints": {**body["joints"], "head": [0.0, 1.0]}}]}, "range"),
        ({**base, "bodies": [{**body, "body_id": -1}]}, "range"),
        ({**base, "seq": -1}, "range"),
        ({**base, "sensor_id": ""}, "range"),
    ]
    for msg, kind in cases:
        payload = messages.encode(msg)
        assert oracle(SKELETON_KEY, payload) == kind
        fuzz.send_bad_then_probe(SKELETON_KEY, payload)


def test_burst_of_garbage_between_frames(fuzz):
    """Hundreds of bad payloads as fast as Zenoh takes them, a valid frame every tenth: exact totals at the end,
    every valid frame accounted for (processed or overwritten by a newer one), the newest one processed."""
    import random

    rng = random.Random(9)
    before = fuzz.status()
    b0 = before["bindings"][0]
    expected: Counter[str] = Counter()
    probes = 0
    for i in range(400):
        key = rng.choice(sorted(INPUTS))
        payload = rng.randbytes(rng.randrange(0, 600))
        if rng.random() < 0.5:  # half of them look like the real thing, truncated
            full = messages.encode(valid_message(key))
            payload = full[: rng.randrange(0, len(full))]
        kind = oracle(key, payload)
        if kind:
            expected[kind] += 1
        fuzz.put(key, payload)
        if i % 10 == 9:
            last = fuzz.probe()
            probes += 1
    after = fuzz.wait_processed(last, before["counters"]["decode_errors_total"] + sum(expected.values()))
    assert Counter(after["counters"]["decode_errors"]) - Counter(before["counters"]["decode_errors"]) == expected
    b1 = after["bindings"][0]
    assert b1["skeletons_in"] - b0["skeletons_in"] == probes
    assert (b1["frames_processed"] - b0["frames_processed"]) + (b1["frames_overwritten"] - b0["frames_overwritten"]) \
        == probes
    fuzz.wait_command(last)
    assert fuzz.daemon.proc.poll() is None


def test_queryables_survive_odd_selectors(fuzz):
    """Status and config queries with parameters and payloads still answer; the daemon keeps serving."""
    for selector in ("teleop/daemon/teleopd0/status?x=1;y", "teleop/daemon/teleopd0/status?_time=[..]",
                     "teleop/daemon/teleopd0/*", "teleop/daemon/**", "teleop/**"):
        list(fuzz.session.get(selector, payload=b"\xc1garbage", timeout=2.0))
    assert query_one(fuzz.session, "teleop/daemon/teleopd0/status")["daemon_id"] == "teleopd0"
    fuzz.wait_processed(fuzz.probe(), 0)


@settings(max_examples=300, deadline=None, database=None)
@given(case=st.one_of(wrong_types(), non_finite(), truncated(), huge_dimensions(), versions(),
                      st.tuples(keys, st.binary(max_size=512))))
def test_decoder_raises_only_message_error(case):
    """In-process: whatever the bytes, decode either returns or raises MessageError (so the kind is meaningful)."""
    key, payload = case
    try:
        messages.decode(payload, expect=INPUTS[key])
    except messages.MessageError:
        pass


def test_non_string_schema_is_counted(fuzz):
    """The decoder bug above must not let a message go uncounted: the bus counts it."""
    for schema in ([], {}, [1, 2]):
        fuzz.send_bad_then_probe(SKELETON_KEY, messages.encode({**skeleton(1), "schema": schema}))


# --- semantic fuzzing: schema-valid messages with adversarial values, against a daemon with every stage on ---


class SemanticHarness:
    """A daemon with every stage on, the fuzzer's sender and oracle, and the command checker on its outputs."""

    def __init__(self, tmp_path, bounds: bool):
        from teleopd.config import PlausibilityConfig, RobotConfig
        from teleopd.ik.model import Robot
        from tools.fuzz_semantic import CommandChecker, Fuzzer

        self.daemon = DaemonProcess(tmp_path, "" if bounds else "[plausibility]\nenabled = false\n")
        self.session = client_session(self.daemon.endpoint)
        self.daemon.wait_ready(self.session)
        self.checker = CommandChecker(self.session, Robot.from_config(RobotConfig()))
        self.fuzzer = Fuzzer(self.session, PlausibilityConfig(enabled=bounds))

    def status(self) -> dict:
        return query_one(self.session, "teleop/daemon/teleopd0/status")

    def send_then_probe(self, depth: dict, skeleton: dict) -> dict:
        """The pair, then a valid pair; Status once the valid one is processed and every rejection counted."""
        self.fuzzer.send(depth, skeleton)
        seq = self.fuzzer.send_valid()
        total = sum(self.fuzzer.expected.values()) if self.fuzzer.bounds.enabled else 0
        deadline = time.monotonic() + 30.0
        while True:
            st_ = self.status()
            if st_["bindings"][0]["last_seq"] == seq and st_["counters"]["implausible_total"] >= total:
                return st_
            if time.monotonic() > deadline or self.daemon.proc.poll() is not None:
                raise AssertionError(f"probe {seq} never processed; daemon "
                                     f"{'exited' if self.daemon.proc.poll() is not None else 'alive'}; last {st_}")
            time.sleep(0.01)

    def close(self) -> None:
        self.checker.close()
        self.session.close()
        self.daemon.stop()


@pytest.fixture(scope="module", params=[True, False], ids=["bounds_on", "bounds_off"])
def semantic(request, tmp_path_factory):
    h = SemanticHarness(tmp_path_factory.mktemp("semantic"), bounds=request.param)
    yield h
    alive = h.daemon.proc.poll() is None
    h.close()
    assert alive, "the daemon died during semantic fuzzing"
    assert h.daemon.proc.returncode == 0


def _semantic_pairs():
    from tools.fuzz_semantic import frame_pairs

    return frame_pairs()


@settings(max_examples=50, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(pair=_semantic_pairs())
def test_adversarial_values_never_crash_and_commands_stay_in_limits(semantic, pair):
    """Absurd but schema-valid frames: never a decode error, exactly the predicted rejections (bounds on), the
    valid frame after is processed, and every command published is finite and within the URDF's limits."""
    st_ = semantic.send_then_probe(*pair)
    assert st_["counters"]["decode_errors_total"] == 0
    if semantic.fuzzer.bounds.enabled:
        assert st_["counters"]["implausible"] == dict(semantic.fuzzer.expected)
        assert st_["counters"]["stage_errors_total"] == 0  # nothing absurd got through to a stage
    assert not semantic.checker.violations, semantic.checker.violations
    assert semantic.checker.checked["JointCommand"] > 0


def test_crafted_adversarial_frames(semantic):
    """The named cases: 16 bodies, all joints in one point, a body behind the sensor, cx = 1e300, a 1×4096 image."""
    import numpy as np

    from .frames import INTRINSICS, STANDING

    one_point = {n: (0.0, 0.0, 2.0) for n in STANDING}
    behind = {n: (x, y, -z) for n, (x, y, z) in STANDING.items()}
    good_depth = messages.depth_frame("kinect0", 0, 0, np.full((480, 640), 3000, np.uint16), INTRINSICS)
    cases = [
        (good_depth, messages.skeleton_frame("kinect0", 0, 0, {i: STANDING for i in range(16)})),
        (good_depth, messages.skeleton_frame("kinect0", 0, 0, {1: one_point})),
        (good_depth, messages.skeleton_frame("kinect0", 0, 0, {1: behind, 2: STANDING})),
        ({**good_depth, "intrinsics": {**INTRINSICS, "cx": 1e300}}, skeleton(0)),
        (messages.depth_frame("kinect0", 0, 0, np.full((4096, 1), 1500, np.uint16),
                              {"fx": 2000.0, "fy": 2000.0, "cx": 0.5, "cy": 2048.0}), skeleton(0)),
    ]
    for d, s in cases:
        semantic.send_then_probe(d, s)
    st_ = semantic.status()
    if semantic.fuzzer.bounds.enabled:
        assert st_["counters"]["implausible"] == dict(semantic.fuzzer.expected)
        assert {"degenerate_body", "joint_range", "principal_point"} <= set(semantic.fuzzer.expected)
    assert not semantic.checker.violations

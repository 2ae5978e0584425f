"""Failure bookkeeping of a binding: counts by kind, the degraded window, when to restart."""

from __future__ import annotations

from teleopd.config import GuardConfig
from teleopd.isolation import StageError, StageFailures


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_kind_names_stage_and_exception_type():
    """StageError's kind is "<stage>.<ExceptionType>" and keeps the original error."""
    e = StageError("gesture", ValueError("Maximum allowed dimension exceeded"))
    assert e.kind == "gesture.ValueError" and isinstance(e.error, ValueError)
    assert "Maximum allowed dimension exceeded" in str(e)


def test_first_of_each_kind_is_reported_once():
    """failed() is True only the first time a kind is seen; counts go on."""
    f = StageFailures(GuardConfig())
    assert f.failed("arm.ValueError") is True
    assert f.failed("arm.ValueError") is False
    assert f.failed("hand.IndexError") is True
    assert dict(f.by_kind) == {"arm.ValueError": 2, "hand.IndexError": 1}


def test_degraded_within_the_window_only():
    """degraded_failures failures within the window mark degraded; it clears once they are older than the window."""
    clock = Clock()
    f = StageFailures(GuardConfig(degraded_failures=3, degraded_window_s=10.0), clock)
    for _ in range(2):
        f.failed("arm.ValueError")
        clock.t += 1.0
    assert not f.degraded
    f.failed("arm.ValueError")
    assert f.degraded
    clock.t += 10.5
    assert not f.degraded


def test_restart_after_consecutive_failures_and_success_resets_the_run():
    """must_restart after restart_after_failures in a row; one good frame starts the run again."""
    f = StageFailures(GuardConfig(restart_after_failures=3))
    f.failed("x.E")
    f.failed("x.E")
    f.succeeded()
    f.failed("x.E")
    f.failed("x.E")
    assert not f.must_restart
    f.failed("x.E")
    assert f.must_restart


def test_a_restart_is_counted_and_degrades_for_a_window():
    """restarted() counts, clears the run, and the binding shows degraded for degraded_window_s."""
    clock = Clock()
    f = StageFailures(GuardConfig(restart_after_failures=1, degraded_window_s=5.0), clock)
    f.failed("x.E")
    f.restarted()
    assert f.restarts == 1 and not f.must_restart and f.degraded
    clock.t += 6.0
    assert not f.degraded


# --- the real runtime, in process (so a stage can be made to fail), over real Zenoh on loopback ---

class Boom:
    """A stage before the arm that raises on the frames whose seq is in `failing`."""

    name = "boom"

    def __init__(self) -> None:
        self.failing: set[int] = set()

    def run(self, frame) -> None:
        if frame.seq in self.failing:
            raise RuntimeError(f"boom on seq {frame.seq}")


async def _run_isolation_scenario(tmp_path) -> None:
    import asyncio
    import time

    import numpy as np

    from teleopd import messages
    from teleopd.config import from_dict
    from teleopd.daemon import Daemon
    from teleopd.stages.arm import ArmStage, GripperStage
    from teleopd.stages.user import UserStage

    from .conftest import client_session, free_port
    from .frames import depth, skeleton

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = from_dict({"zenoh": {"listen": [endpoint]},
                     "guard": {"degraded_failures": 5, "degraded_window_s": 30.0, "restart_after_failures": 20},
                     "bindings": [{"hand": {"enabled": False}, "gesture": {"enabled": False}}]})
    arm = ArmStage(cfg.bindings[0])
    boom = Boom()
    daemon = Daemon(cfg, [[UserStage(), boom, arm, GripperStage(arm)]])
    task = asyncio.create_task(daemon.run())
    s = client_session(endpoint)
    commands: list[dict] = []
    sub = s.declare_subscriber("teleop/robot/arm0/joints",
                               lambda sample: commands.append(messages.decode(sample.payload.to_bytes())))
    seq = 0

    async def send(n: int) -> None:
        nonlocal seq
        for _ in range(n):
            seq += 1
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
            await asyncio.sleep(1 / 30)

    async def until(predicate, what: str, timeout: float = 20.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if task.done():
                task.result()
                raise AssertionError("the daemon ended")
            if hasattr(daemon, "bindings") and daemon.bindings and predicate(daemon.status()):
                return daemon.status()
            await asyncio.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}: {daemon.status()}")

    try:
        while not await asyncio.to_thread(
                lambda: any(r.ok is not None for r in s.liveliness().get("teleop/daemon/teleopd0", timeout=1.0))):
            pass
        await send(10)
        await until(lambda st: st["bindings"][0]["last_seq"] == seq, "tracking")
        # One failing frame: dropped and counted, the next one goes through, not degraded.
        boom.failing = {seq + 1}
        await send(3)
        st = await until(lambda st: st["bindings"][0]["last_seq"] == seq, "the frame after the failure")
        assert st["bindings"][0]["stage_errors"] == {"boom.RuntimeError": 1}
        assert st["counters"]["stage_errors_total"] == 1 and not st["bindings"][0]["degraded"]
        # Every frame fails for a while: degraded, the arm holds (stale input), never silent, never a jump.
        boom.failing = set(range(seq + 1, seq + 200))
        before = len(commands)
        await send(15)
        st = await until(lambda st: st["bindings"][0]["degraded"], "degraded")
        during = commands[before:]
        assert during and during[-1]["state"] == "hold", [c["state"] for c in during]
        held = [c for c in during if c["state"] == "hold"]
        assert np.allclose(held[-1]["velocities"], 0.0)
        # Past restart_after_failures in a row: the binding restarts with fresh stages (no failing one now).
        await send(10)
        st = await until(lambda st: st["bindings"][0]["restarts"] == 1, "a restart")
        assert st["counters"]["binding_restarts"] == 1
        await send(10)
        st = await until(lambda st: st["bindings"][0]["last_seq"] == seq and st["bindings"][0]["state"] == "tracking",
                         "tracking after the restart")
        assert task.done() is False
        seqs = [c["seq"] for c in commands]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "command seq continues across the restart"
        q = np.array([c["positions"] for c in commands])
        assert np.all(np.abs(np.diff(q, axis=0)) < 0.2), "no jump in commanded positions"
    finally:
        sub.undeclare()
        s.close()
        daemon.stop_event.set()
        await task


def test_failing_stage_drops_frames_degrades_holds_and_restarts(tmp_path):
    """One failing frame is dropped and counted; a run of them degrades the binding while the arm holds; past
    restart_after_failures the binding restarts with fresh stages, commands continuing without a jump or a seq reset."""
    import asyncio

    asyncio.run(_run_isolation_scenario(tmp_path))

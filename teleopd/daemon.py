"""The daemon runtime: Zenoh inputs to per-binding pipelines to published commands, with Status."""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import signal
import sys
import threading
import time
from collections import Counter, deque
from concurrent.futures import Executor, Future
from typing import Callable

import zenoh

from . import keys, messages, plausibility
from .batching import RecognitionWorker
from .bus import DecodeCounters, LatestSlot, Publisher, decode_checked, open_session, reply_msg, subscribe_decoded
from .config import BindingConfig, Config, to_dict
from .feedback import subscribe_joint_states
from .isolation import StageError, StageFailures
from .metrics import LatencyWindow
from .pairing import Pairer
from .pipeline import Frame, Pipeline, Stage, bodies_from_skeleton, confidence_from_skeleton
from .recognition import HUNG_S, RecognitionProcess
from .recognition import STAGES as REMOTE_STAGES
from .stages import build_recognition, build_stages

log = logging.getLogger("teleopd")

PAIRER_KEEP = 4  # depth frames kept for pairing
# After a frame's JointCommand is put, its depth frame is decoded and handed to recognition at least this much later:
# the decode and the copy to the recognition process (~0.5 ms of CPU) would otherwise compete on a 2-core host with
# the command's own send and receipt in the next few hundred microseconds (they took the p90 of put -> received from
# 0.3 to 0.8 ms). asyncio's selector sleeps whole milliseconds; recognition takes several anyway.
DEPTH_AFTER_COMMAND_S = 0.001
# Nor is the loop woken right after the put (its wake-up cost the command ~0.13 ms of put -> received, and waking
# it as the frame comes slows the command path as much): it sets itself a timer for the next frame, one interval
# between the last two commands plus this margin after the last one, and the command path wakes it only if that
# timer has gone off already (a late frame, or the first).
PAIR_MARGIN_S = 0.003
RESTART_PAUSE_S = 0.2  # between a binding's failure and its restart: a failing restart cannot spin the loop

# Output name (as stages emit it) -> (key function, schema, is a robot command).
OUTPUTS = {
    "hand": (keys.hand, "teleop.HandState", False),
    "hand_crop": (keys.hand_crop, "teleop.HandCrop", False),
    "gesture": (keys.gesture, "teleop.GestureEvent", False),
    "joints": (keys.joints, "teleop.JointCommand", True),
    "gripper": (keys.gripper, "teleop.GripperCommand", True),
}


def _replier(key: str, answer: Callable[[], tuple[bytes, str]]) -> Callable[[zenoh.Query], None]:
    """A queryable handler answering with a stage's (payload, encoding) on the concrete key."""

    def reply(query: zenoh.Query) -> None:
        payload, encoding = answer()
        query.reply(key, payload, encoding=zenoh.Encoding(encoding))

    return reply


class BindingRuntime:
    """One sensor → robot binding: its inputs, pairing, pipeline and publishers."""

    def __init__(self, session: zenoh.Session, config: Config, binding: BindingConfig,
                 counters: DecodeCounters, loop: asyncio.AbstractEventLoop, stages: list[Stage] | None = None,
                 implausible: DecodeCounters | None = None, recognition: Executor | None = None,
                 remote: RecognitionProcess | None = None, index: int = 0):
        self.cfg = binding
        # Recognition in the child process (binding `index` there); the thread worker or inline meanwhile.
        self._remote = remote
        self.index = index
        self._remote_status: dict = {}  # the child's stage Status fields, from its latest answer
        # Recognition off the loop: at most one frame in the worker per binding, the newest one waiting.
        self._recognition = recognition
        self._in_flight: Future | None = None
        # A short queue rides out a slow frame (the first CNN calls, a busy moment) without losing any;
        # under a sustained overload the oldest waiting frame gives way to the newest.
        self._waiting: deque[Frame] = deque(maxlen=config.recognition_queue_frames)
        self._fatal: BaseException | None = None  # a recognition failure that asks for a restart
        self.recognition_overwritten = 0  # frames whose recognition a newer frame replaced while the worker was busy
        self.recognition_latency = LatencyWindow()
        self._session = session
        self._loop = loop
        prefix = self._prefix = config.zenoh.prefix
        self.failures = StageFailures(config.guard)
        self.skeletons = LatestSlot(loop, notify=self._on_skeleton)
        # The stages' state and the binding's counters: the command path runs in Zenoh's thread (see
        # _deliver_skeleton), everything else that touches them on the loop. Reentrant: a failure's idle tick.
        self._lock = threading.RLock()
        self._wake = asyncio.Event()  # the binding's task: a skeleton, a frame to pair, or a failure
        self._running = False  # the binding's task runs (not while it restarts)
        # Frames whose command went out and whose depth is still to be paired for recognition (newest last).
        self._unpaired: deque[tuple[Frame, dict, int]] = deque(maxlen=config.recognition_queue_frames + 1)
        self.pairer = Pairer(int(config.pairing.tolerance_ms * 1e6), keep=PAIRER_KEEP)
        self.wait_depth_s = config.pairing.wait_depth_ms / 1e3
        self._depth_arrived = asyncio.Event()
        self._depth_in: deque[zenoh.ZBytes] = deque()  # payloads from Zenoh's thread, decoded and paired on the loop
        self._depth_dropped = 0  # queued depth frames a newer one pushed out before the loop took them
        self._want_depth = False  # the loop waits for a depth frame: wake it when one comes
        self._pair_timer = False  # a loop timer will wake the binding's task for the next frame
        self._command_done_s = self._previous_done_s = 0.0  # when the last two command paths were done
        self.depth_received = 0
        self._last_depth_s: float | None = None
        self.processed = 0
        self.last_seq: int | None = None
        self.last_stamp_ns = 0
        self.rejected: Counter[str] = Counter()  # valid frames not processed, by reason
        self.last_recv_ns: int | None = None
        self.e2e = LatencyWindow()
        self.pipeline = Pipeline(stages if stages is not None else build_stages(binding, lazy=remote is not None))
        self.publishers: dict[str, Publisher] = {}
        self.ros2 = None  # the binding's ROS 2 topics (ros2.BindingTopics) while [ros2] is enabled
        for name, (key_of, schema, command) in OUTPUTS.items():
            ident = binding.robot_id if key_of in (keys.joints, keys.gripper) else binding.sensor_id
            self.publishers[name] = Publisher(session, key_of(prefix, ident), schema, command=command)
        # Physically absurd messages are refused before the slot or the pairer sees them: skeletons in Zenoh's
        # thread, depth frames on the loop as it takes them (see _offer_depth).
        self._plausible = plausible = dict(check=lambda msg: plausibility.check(msg, config.plausibility),
                                           rejected=implausible)
        self._depth_key = keys.depth(prefix, binding.sensor_id)
        self._subs = [
            subscribe_decoded(session, keys.skeleton(prefix, binding.sensor_id), "teleop.SkeletonFrame",
                              counters, self._deliver_skeleton, **plausible),
            session.declare_subscriber(self._depth_key, self._offer_depth),
        ]
        self._counters = counters
        self._queryables: list = []  # the stages' own queryables and subscriptions, declared again on a restart
        self._declare_stage_entities()

    def _declare_stage_entities(self) -> None:
        for entity in self._queryables:
            entity.undeclare()
        self._queryables = []
        for stage in self.pipeline.stages:
            for key_suffix, answer in getattr(stage, "queryables", lambda: [])():
                key = f"{self._prefix}/{key_suffix}"
                # Replies go out on the concrete key, so a wildcard query can tell the answering binding apart.
                self._queryables.append(self._session.declare_queryable(key, _replier(key, answer)))
            for key_suffix, schema, deliver in getattr(stage, "subscriptions", lambda: [])():
                self._queryables.append(subscribe_decoded(self._session, f"{self._prefix}/{key_suffix}", schema,
                                                          self._counters, deliver))

    def _offer_depth(self, sample: zenoh.Sample) -> None:
        """In Zenoh's thread: queue the payload; the loop decodes it when it pairs (a skeleton, which comes right
        after its depth frame on the same link, would otherwise wait behind the depth frame's decode in this
        thread). The loop is woken only while it waits for a depth frame (one hop less per frame: the skeleton
        wakes it anyway). A payload in the sensor's shared memory stays there until decoded: at most
        2 x PAIRER_KEEP per binding, normally the one whose skeleton is on its way."""
        if len(self._depth_in) >= 2 * PAIRER_KEEP:  # the loop is late: the pairer would evict it unpaired anyway
            if self._decode_depth(self._depth_in.popleft()) is not None:  # (a bad one still counts as such)
                self._depth_dropped += 1
        self._depth_in.append(sample.payload)
        if self._want_depth:
            self._loop.call_soon_threadsafe(self._depth_arrived.set)

    def _decode_depth(self, payload: zenoh.ZBytes) -> dict | None:
        return decode_checked(payload.to_bytes(), self._depth_key, "teleop.DepthFrame", self._counters,
                              **self._plausible)

    def _take_depth(self) -> None:
        """On the loop: the depth frames queued since, decoded (bad ones counted), into the pairer."""
        while True:
            try:
                payload = self._depth_in.popleft()
            except IndexError:  # empty (Zenoh's thread may take the last one out at the same time)
                return
            msg = self._decode_depth(payload)
            if msg is None:
                continue
            if msg["sensor_id"] != self.cfg.sensor_id:
                self.rejected["sensor_id_mismatch"] += 1
                continue
            self.depth_received += 1
            self._last_depth_s = time.monotonic()
            self.pairer.add_depth(msg)

    async def _await_depth(self, skeleton: dict, before: int) -> dict | None:
        """The skeleton's depth frame: the same seq, waited for while it can still come, else the nearest stamp."""
        self._take_depth()
        depth = self.pairer.match(skeleton, same_seq_only=True)
        # The depth frame of the same seq usually lands within a few ms of its skeleton: wait for it
        # while the sensor is sending depth at all (or for the very first frame, before any depth
        # could be seen) and it can still come, then take the nearest stamp.
        depth_live = (before == 0 if self._last_depth_s is None
                      else time.monotonic() - self._last_depth_s < 1.0)
        deadline = time.monotonic() + (self.wait_depth_s if depth_live else 0.0)
        while depth is None and self.pairer.may_still_arrive(skeleton) and time.monotonic() < deadline:
            self._depth_arrived.clear()
            self._want_depth = True
            try:
                self._take_depth()
                depth = self.pairer.match(skeleton, same_seq_only=True)
                if depth is not None:
                    break
                await asyncio.wait_for(self._depth_arrived.wait(), timeout=deadline - time.monotonic())
            except TimeoutError:
                break
            finally:
                self._want_depth = False
            self._take_depth()
            depth = self.pairer.match(skeleton, same_seq_only=True)
        return depth or self.pairer.match(skeleton)

    def _deliver_skeleton(self, skeleton: dict, recv_ns: int) -> None:
        """In Zenoh's thread, as soon as a skeleton is validated. With recognition offloaded and the binding running,
        its command path runs right here, under the binding's lock: the hop to the loop (its wake-up, ~0.1 ms of
        every command) comes after the JointCommand is out, for the depth pairing and recognition. Otherwise the
        slot wakes the loop, which runs the frame."""
        if self._running and self._offloaded:
            with self._lock:
                if self._running:  # (not while the binding restarts: the loop takes it then)
                    self.skeletons.offer(skeleton, recv_ns, wake=False)  # counted, and any older one overwritten
                    if self._command_now() and not self._pair_timer:  # else the loop's timer for this frame does
                        self._loop.call_soon_threadsafe(self._wake.set)
                    return
        self.skeletons.offer(skeleton, recv_ns)

    def _on_skeleton(self) -> None:
        """On the loop, as soon as a skeleton comes into the empty slot (the binding's task runs it unless
        recognition is offloaded)."""
        if not (self._running and self._offloaded):
            self._wake.set()
            return
        with self._lock:
            if self._command_now():
                self._wake.set()

    def _command_now(self) -> bool:
        """The command path of the skeleton in the slot (recognition offloaded; the command path needs no depth);
        the binding's task then pairs the depth for recognition after the JointCommand is out. Whether that task
        has something to do (a frame to recognize, a failure)."""
        item = self.skeletons.take()
        if item is None:
            return False
        skeleton, recv_ns = item
        reason = self._reject(skeleton)
        if reason:
            self.rejected[reason] += 1
            return False
        try:
            frame = self._command(skeleton, None, recv_ns)
        except RuntimeError as e:  # too many failures in a row: the binding's task restarts it
            self._fatal = e
            frame = None
        if frame is not None:
            if len(self._unpaired) == self._unpaired.maxlen:
                self.recognition_overwritten += 1
            self._unpaired.append((frame, skeleton, self.processed - 1))
            self._previous_done_s, self._command_done_s = self._command_done_s, time.monotonic()
        return True

    def _set_pair_timer(self) -> None:
        """On the loop, once frames waiting for their depth were handed on: wake the task for the next one (never
        again until a frame comes: a timer gone off finding none is not set again, the command path wakes the task)."""
        interval = self._command_done_s - self._previous_done_s
        due = self._command_done_s + interval + PAIR_MARGIN_S
        if not self._pair_timer and 0 < interval < 1.0 and due > time.monotonic():
            self._pair_timer = True
            self._loop.call_at(due, self._pair_timer_fired)

    def _pair_timer_fired(self) -> None:
        self._pair_timer = False  # (before the task looks: a command done after this wakes it itself)
        self._wake.set()

    async def run(self, idle_period_s: float) -> None:
        """Process the newest skeleton (+ depth) as it arrives; tick stages when input is quiet."""
        self._running = True
        try:
            self._on_skeleton()  # one that came while the binding restarted
            while True:
                try:
                    await asyncio.wait_for(self._wake.wait(), timeout=idle_period_s)
                except TimeoutError:
                    pass
                self._wake.clear()
                if self._fatal is not None:
                    fatal, self._fatal = self._fatal, None
                    raise fatal
                if self._offloaded:
                    if not self._unpaired:
                        with self._lock:
                            self._idle()
                    wait_s = self._command_done_s + DEPTH_AFTER_COMMAND_S - time.monotonic()
                    if self._unpaired and wait_s > 0:
                        await asyncio.sleep(wait_s)
                    handed = False
                    while self._unpaired:
                        frame, skeleton, before = self._unpaired.popleft()
                        depth = await self._await_depth(skeleton, before)
                        if depth is not None:
                            frame.depth, frame.intrinsics = depth["depth"], depth["intrinsics"]
                        with self._lock:
                            self._recognize(frame)
                            self._background()
                        handed = True
                    if handed:
                        self._set_pair_timer()
                    continue
                with self._lock:
                    item = self.skeletons.take()
                    if item is None:
                        self._idle()
                        continue
                    skeleton, recv_ns = item
                    reason = self._reject(skeleton)
                    if reason:
                        self.rejected[reason] += 1
                        continue
                depth = await self._await_depth(skeleton, self.processed)
                with self._lock:
                    self._command(skeleton, depth, recv_ns)
        finally:
            self._running = False

    @property
    def _offloaded(self) -> bool:
        """Whether the recognition stages run off this frame's turn (worker thread or child process)."""
        return ((self._recognition is not None or self._remote is not None)
                and self.pipeline.command_path < len(self.pipeline.stages))

    def _reject(self, skeleton: dict) -> str:
        """Why a valid skeleton must not drive the arm ("" if it may)."""
        if skeleton["sensor_id"] != self.cfg.sensor_id:
            return "sensor_id_mismatch"
        if (
            self.last_seq is not None
            and skeleton["seq"] <= self.last_seq
            and skeleton["stamp_ns"] <= self.last_stamp_ns
        ):
            # A duplicate or a replay of old frames. A restarted sensor also counts seq from 0 again,
            # but its stamps are newer, so it is followed.
            return "stale_frame"
        return ""

    def _command(self, skeleton: dict, depth: dict | None, recv_ns: int) -> Frame | None:
        """Run the frame's command path (the whole pipeline when nothing is offloaded); the frame, or None if lost."""
        frame = Frame(
            sensor_id=self.cfg.sensor_id, seq=skeleton["seq"], stamp_ns=skeleton["stamp_ns"], recv_ns=recv_ns,
            now_s=time.monotonic(), bodies=bodies_from_skeleton(skeleton),
            withheld=frozenset(skeleton.get(plausibility.WITHHELD, ())), confidence=confidence_from_skeleton(skeleton),
            depth=depth["depth"] if depth else None, intrinsics=depth["intrinsics"] if depth else None,
        )
        offload = self._offloaded
        if not self._run_stages(frame, stop=self.pipeline.command_path if offload else None):
            return None
        if not offload:
            self.failures.succeeded()  # else once its recognition is through too
        self.processed += 1
        self.last_seq, self.last_stamp_ns, self.last_recv_ns = frame.seq, frame.stamp_ns, recv_ns
        self.e2e.add((time.monotonic_ns() - recv_ns) / 1e6)
        if not offload:
            self._background()  # (offloaded, the loop runs it as it hands the frame to recognition)
        return frame

    def _run_stages(self, frame: Frame, start: int = 0, stop: int | None = None) -> bool:
        """Run part of the pipeline; a failure is counted and handled (False), never raised."""
        try:
            self.pipeline.run(frame, self._publish, start, stop)
        except StageError as e:
            self._failed(e, frame.seq)
            return False
        except Exception as e:  # publishing its messages failed
            self._failed(StageError("publish", e), frame.seq)
            return False
        return True

    def _recognize(self, frame: Frame) -> None:
        """Hand the frame's recognition stages to the worker; while it is busy with ours, frames queue (bounded)."""
        if self._in_flight is not None:
            if len(self._waiting) == self._waiting.maxlen:
                self.recognition_overwritten += 1
            self._waiting.append(frame)
            return
        pipeline = self.pipeline
        if self._remote_ready:
            future = self._remote.submit(self.index, frame)
            self._in_flight = future
            future.add_done_callback(lambda f: self._recognized_remote(f, pipeline, frame))
        elif self._recognition is not None:
            future = self._recognition.submit(self._recognition_stages, pipeline, frame)
            self._in_flight = future
            future.add_done_callback(lambda f: self._loop.call_soon_threadsafe(self._recognized, f, pipeline, frame))
        elif self._run_stages(frame, start=pipeline.command_path):  # the stand-ins, while the child loads
            self.failures.succeeded()
            self.recognition_latency.add((time.monotonic_ns() - frame.recv_ns) / 1e6)

    @property
    def _remote_ready(self) -> bool:
        return self._remote is not None and self._remote.ready and self._remote_tail is not None

    @property
    def _remote_tail(self) -> int | None:
        """Where the stages the parent runs after the child's begin (the gripper); None if the child cannot serve
        this pipeline (a stage after the arm that is not one of the child's, before them)."""
        stages, i = self.pipeline.stages, self.pipeline.command_path
        while i < len(stages) and stages[i].name in REMOTE_STAGES:
            i += 1
        if i == self.pipeline.command_path or any(s.name in REMOTE_STAGES for s in stages[i:]):
            return None
        return i

    def _recognized_remote(self, future: asyncio.Future, pipeline: Pipeline, frame: Frame) -> None:
        """Back from the child: publish its messages, apply its gesture actions, then the parent's stages after it."""
        with self._lock:
            self._recognized_remote_locked(future, pipeline, frame)

    def _recognized_remote_locked(self, future: asyncio.Future, pipeline: Pipeline, frame: Frame) -> None:
        self._in_flight = None
        if future.cancelled():  # the daemon is stopping
            return
        try:
            if pipeline is not self.pipeline:
                pass  # the binding restarted meanwhile: that frame belonged to the old stages
            elif future.exception() is not None:  # the child died with it
                self._failed(StageError("recognition", future.exception()), frame.seq)
            else:
                self._remote_done(future.result(), frame)
        except RuntimeError as e:  # too many failures in a row: the binding's task restarts it
            self._fatal = e
            return
        waiting = self._waiting.popleft() if self._waiting else None
        if waiting is not None:
            self._recognize(waiting)

    def _remote_done(self, result, frame: Frame) -> None:
        for name, ms in result.times_ms.items():
            if name in self.pipeline.latency:
                self.pipeline.latency[name].add(ms)
        self._remote_status = result.status
        arm = next(s for s in self.pipeline.stages if s.name == "arm")
        for action in result.actions:  # shows in the JointCommands made from now on
            arm.apply(action)
        try:
            self._publish(result.outputs)
        except Exception as e:
            self._failed(StageError("publish", e), frame.seq)
            return
        error = result.stage_error()
        if error is not None:
            self._failed(error, frame.seq)
            return
        if result.hand is not None:
            frame.results["hand"] = result.hand
        if self._run_stages(frame, start=self._remote_tail):
            self.failures.succeeded()
            self.recognition_latency.add((time.monotonic_ns() - frame.recv_ns) / 1e6)

    def _recognition_stages(self, pipeline: Pipeline, frame: Frame):
        """In the worker thread: the stages after the command path, as steps the worker batches with other
        bindings' (teleopd.batching); what they publish goes out from here."""
        return pipeline.steps(frame, self._publish, start=pipeline.command_path)

    def _recognized(self, future: Future, pipeline: Pipeline, frame: Frame) -> None:
        """Back on the loop: count the outcome, then start the waiting frame."""
        with self._lock:
            self._recognized_locked(future, pipeline, frame)

    def _recognized_locked(self, future: Future, pipeline: Pipeline, frame: Frame) -> None:
        self._in_flight = None
        if future.cancelled():  # the worker shut down with the daemon
            return
        error = future.exception()
        if pipeline is not self.pipeline:
            pass  # the binding restarted meanwhile: that frame belonged to the old stages
        elif error is None:
            self.failures.succeeded()
            self.recognition_latency.add((time.monotonic_ns() - frame.recv_ns) / 1e6)
        else:
            try:
                self._failed(error if isinstance(error, StageError) else StageError("publish", error), frame.seq)
            except RuntimeError as e:  # too many failures in a row: the binding's task restarts it
                self._fatal = e
                return
        waiting = self._waiting.popleft() if self._waiting else None
        if waiting is not None:
            self._recognize(waiting)

    def _failed(self, e: StageError, seq: int) -> None:
        """One frame lost to a stage: count it, log each kind once in full, then keep the arm's stale-input rule."""
        where = f"{self.cfg.sensor_id}->{self.cfg.robot_id}"
        if self.failures.failed(e.kind):
            log.error("binding %s: frame seq=%d dropped, %s [kind=%s]", where, seq, e, e.kind, exc_info=e.error)
        else:  # rate-limited by the log's repeat filter, per kind
            log.warning(f"binding {where}: frame dropped, stage raised again [kind={e.kind}]")
        if self.failures.must_restart:
            raise RuntimeError(f"{self.failures.consecutive} consecutive frames failed (last: {e.kind})") from e
        self._idle()  # frames that all fail are stale input to the arm: it holds, it is never left silent

    def _background(self) -> None:
        """The stages' work left for after a frame's commands are out (the IK's share of a search for another
        solution): not in the few hundred microseconds in which the JointCommand travels."""
        for stage in self.pipeline.stages:
            background = getattr(stage, "background", None)
            if background is not None:
                try:
                    background()
                except Exception as e:
                    self.failures.failed(StageError(stage.name, e).kind)
                    log.warning(f"binding {self.cfg.sensor_id}->{self.cfg.robot_id}: background work of stage "
                                f"{stage.name} raised [kind={stage.name}.{type(e).__name__}]")

    def _idle(self) -> None:
        self._take_depth()  # depth frames without skeletons are still counted (and kept for pairing)
        now_s = time.monotonic()
        for stage in self.pipeline.stages:
            idle = getattr(stage, "idle", None)
            if idle is not None:
                try:
                    outputs = idle(now_s)
                except Exception as e:
                    self.failures.failed(StageError(stage.name, e).kind)
                    log.warning(f"binding {self.cfg.sensor_id}->{self.cfg.robot_id}: idle tick of stage "
                                f"{stage.name} raised [kind={stage.name}.{type(e).__name__}]")
                    continue
                self._publish(outputs)

    async def restart(self) -> None:
        """Fresh stage state (models stay cached); the arm keeps its commanded motion so the robot never jumps."""
        old = {stage.name: stage for stage in self.pipeline.stages}
        stages = await self._loop.run_in_executor(None, build_stages, self.cfg, self._remote is not None)
        with self._lock:  # a command path already under way in Zenoh's thread finishes on the old stages first
            for stage in stages:
                carry_over = getattr(stage, "carry_over", None)
                if carry_over is not None and stage.name in old:
                    carry_over(old[stage.name])
            self.pipeline = Pipeline(stages)
            if self._remote is not None:
                self._remote.reset(self.index)
        self._declare_stage_entities()
        with self._lock:
            self.failures.restarted()

    @property
    def loading(self) -> bool:
        """Whether a recognition stage is still a stand-in whose model loads in the background."""
        return not self._remote_ready and any(getattr(stage, "loading", False) for stage in self.pipeline.stages)

    def install(self, built: dict[str, Stage]) -> None:
        """Put the recognition stages built in the background in place of their stand-ins."""
        with self._lock:
            stages = self.pipeline.stages
            for i, stage in enumerate(stages):
                if getattr(stage, "loading", False) and stage.name in built:
                    stages[i] = built[stage.name]  # one list item: a frame in the worker sees the old or the new

    def _publish(self, outputs: list[tuple[str, dict]]) -> None:
        for name, msg in outputs:
            pub = self.publishers[name]
            if name == "hand_crop" and self.cfg.hand.publish_crop == "auto" and not pub.has_subscribers():
                continue  # debug images cost bandwidth: only while someone looks
            pub.put(msg)
        if self.ros2 is not None:
            self.ros2.publish(outputs)  # after every teleop message is out; counts its failures, never raises

    def status(self) -> dict:
        with self._lock:  # (from Zenoh's thread or the loop)
            return self._status()

    def _status(self) -> dict:
        state = {}
        for stage in self.pipeline.stages:
            try:
                state.update(getattr(stage, "status", lambda: {})())
            except Exception as e:  # Status must always answer
                state[f"{stage.name}_status_error"] = type(e).__name__
        if self._remote_ready:
            state.update(self._remote_status)
        age_ms = None if self.last_recv_ns is None else round((time.monotonic_ns() - self.last_recv_ns) / 1e6, 1)
        return {
            "sensor_id": self.cfg.sensor_id, "robot_id": self.cfg.robot_id,
            "skeletons_in": self.skeletons.received, "depth_in": self.depth_received + self._depth_dropped,
            "frames_processed": self.processed, "frames_overwritten": self.skeletons.overwritten,
            "depth_unpaired": self.pairer.unpaired_depth + self._depth_dropped, "frames_rejected": dict(self.rejected),
            "last_seq": self.last_seq, "input_age_ms": age_ms,
            "stage_errors": dict(self.failures.by_kind), "degraded": self.failures.degraded,
            "restarts": self.failures.restarts, "recognition_models": "loading" if self.loading else "loaded",
            **({"recognition_overwritten": self.recognition_overwritten,
                "recognition_pending": (self._in_flight is not None) + len(self._waiting)}
               if self._offloaded else {}),
            **({"ros2": self.ros2.status()} if self.ros2 is not None else {}),
            "latency_ms": {"e2e": self.e2e.summary(),
                           **({"recognition": self.recognition_latency.summary()} if self._offloaded else {}),
                           **{f"stage.{k}": v.summary() for k, v in self.pipeline.latency.items()}},
            **state,
        }

    def close(self) -> None:
        for entity in self._subs + self._queryables:
            entity.undeclare()
        for pub in self.publishers.values():
            pub.undeclare()


def _with_stand_ins(binding: BindingConfig, stages: list[Stage]) -> list[Stage]:
    """Prepared stages with the recognition ones replaced by stand-ins: the child process loads its own."""
    from .stages.loading import LoadingGesture, LoadingHand

    swap = {"hand": lambda: LoadingHand(binding), "gesture": LoadingGesture}
    return [swap[s.name]() if s.name in swap and not getattr(s, "loading", False) else s for s in stages]


class Daemon:
    """The whole process: one Zenoh session, several bindings, Status and config on the bus."""

    def __init__(self, config: Config, stages: list[list[Stage]] | None = None):
        self.config = config
        self._stages = stages  # per binding, built beforehand (a reload checks them); None: built in run()
        self.counters = DecodeCounters()
        self.implausible = DecodeCounters(what="implausible message")
        self.started = time.monotonic()
        self.stop_event = asyncio.Event()
        self._worker: RecognitionWorker | None = None
        self._child: RecognitionProcess | None = None

    def status(self) -> dict:
        bindings = [b.status() for b in self.bindings]
        decode_errors = self.counters.snapshot()
        implausible = self.implausible.snapshot()
        counters = {
            "frames_in": sum(b["skeletons_in"] + b["depth_in"] for b in bindings),
            "frames_processed": sum(b["frames_processed"] for b in bindings),
            "frames_overwritten": sum(b["frames_overwritten"] for b in bindings),
            "depth_unpaired": sum(b["depth_unpaired"] for b in bindings),
            "decode_errors": decode_errors,
            "decode_errors_total": sum(decode_errors.values()),
            "implausible": implausible,
            "implausible_total": sum(implausible.values()),
            "stage_errors_total": sum(sum(b["stage_errors"].values()) for b in bindings),
            "binding_restarts": sum(b["restarts"] for b in bindings),
        }
        if self._worker is not None:  # frames / batches: how many bindings one batched pass served on average
            counters.update(recognition_batches=self._worker.batches, recognition_frames=self._worker.jobs)
        if self._child is not None:
            counters.update(recognition_batches=self._child.batches, recognition_frames=self._child.frames,
                            **self._child.status())
        latency = {"e2e": bindings[0]["latency_ms"]["e2e"]} if len(bindings) == 1 else {}
        return messages.make("teleop.Status", daemon_id=self.config.daemon_id, stamp_ns=time.time_ns(),
                             uptime_s=round(time.monotonic() - self.started, 3), counters=counters,
                             latency_ms=latency, bindings=bindings)

    async def run(self, on_ready: Callable[[], None] | None = None) -> None:
        loop = asyncio.get_running_loop()
        cfg = self.config
        prefix = cfg.zenoh.prefix
        session = open_session(cfg.zenoh, shm_pool=False)  # it publishes small messages only: no 16 MiB pool
        entities: list = []
        self.bindings: list[BindingRuntime] = []
        recognition: RecognitionWorker | None = None
        child: RecognitionProcess | None = None
        try:
            if cfg.recognition_process and any(b.hand.enabled or b.gesture.enabled for b in cfg.bindings):
                # Stand-ins in this process (their weights' headers checked now); the models load in the child.
                child = self._child = RecognitionProcess(cfg, loop)
                stages = [_with_stand_ins(b, st) if st else build_stages(b, lazy=True)
                          for b, st in zip(cfg.bindings, self._stages or [None] * len(cfg.bindings), strict=True)]
                lazy = False
            else:
                lazy = self._stages is None and cfg.lazy_recognition
                stages = self._stages or ([build_stages(b, lazy=True) for b in cfg.bindings] if lazy
                                          else [None] * len(cfg.bindings))
            self._stages = None  # used once: stages hold per-run state
            if cfg.recognition_thread and child is None:
                recognition = self._worker = RecognitionWorker()
                # The loop takes the GIL back within 1 ms of the worker's Python code, not 5 ms: the command
                # path stays first while the worker mostly runs torch and OpenCV, which release the GIL.
                sys.setswitchinterval(0.001)
            self.bindings = [BindingRuntime(session, cfg, b, self.counters, loop, st, self.implausible, recognition,
                                            child, i)
                             for i, (b, st) in enumerate(zip(cfg.bindings, stages, strict=True))]
            if child is not None:
                child.start()
                if not cfg.lazy_recognition:  # the models before READY
                    await self._child_ready(child)
            if cfg.ros2.enabled:
                from .ros2 import Ros2Node  # rosbags is only needed when it is on

                ros2 = Ros2Node(session, cfg)
                entities.append(ros2)
                for b in self.bindings:
                    b.ros2 = ros2.topics_for(b.cfg)
                    for monitor in [s.feedback for s in b.pipeline.stages if hasattr(s, "feedback")]:
                        # measured state also as ROS 2 JointState on /<namespace>/<robot_id>/joint_states
                        entities.append(subscribe_joint_states(session, cfg.ros2, b.cfg.robot_id, monitor,
                                                               self.counters))
            status_key = keys.status(prefix, cfg.daemon_id)
            status_pub = Publisher(session, status_key, "teleop.Status")
            entities.append(status_pub)
            entities.append(session.declare_queryable(
                status_key, lambda q: loop.call_soon_threadsafe(reply_msg, q, self.status(), status_key)))
            config_json = json.dumps(to_dict(cfg)).encode()
            config_key = keys.config(prefix, cfg.daemon_id)
            entities.append(session.declare_queryable(
                config_key, lambda q: q.reply(config_key, config_json, encoding=zenoh.Encoding.APPLICATION_JSON)))
            token = session.liveliness().declare_token(keys.liveliness(prefix, cfg.daemon_id))
            entities.append(token)
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.stop_event.set)
            idle_period = min(1.0 / b.safety.publish_rate_hz for b in cfg.bindings)
            tasks = [asyncio.create_task(self._guard(b, idle_period), name=f"binding:{b.cfg.sensor_id}")
                     for b in self.bindings]
            tasks.append(asyncio.create_task(self._status_loop(status_pub), name="status"))
            # What start-up built (URDF, IK, stages, Zenoh) lives as long as the daemon: out of the collector's
            # sight, a full collection scans only what frames allocate (~10 ms of a stalled loop otherwise).
            gc.freeze()
            log.info("ready: daemon_id=%s bindings=%s prefix=%s mode=%s", cfg.daemon_id,
                     ",".join(f"{b.sensor_id}->{b.robot_id}" for b in cfg.bindings), prefix, cfg.zenoh.mode)
            if on_ready:
                on_ready()
            if lazy:
                tasks.append(asyncio.create_task(self._load_recognition(), name="recognition-loading"))
            if child is not None:
                tasks.append(asyncio.create_task(self._supervise(child), name="recognition-process"))
            stop = asyncio.create_task(self.stop_event.wait())
            done, _ = await asyncio.wait([stop, *tasks], return_when=asyncio.FIRST_COMPLETED)
            for task in tasks:
                task.cancel()
            for task in done:
                if task is not stop and task.exception():
                    raise task.exception()
            log.info("stopping")
        finally:
            if recognition is not None:  # before the publishers go: its last frames still publish
                recognition.shutdown(wait=True, cancel_futures=True)
            if child is not None:
                child.close()
            for b in self.bindings:
                b.close()
            for entity in reversed(entities):
                entity.undeclare()
            session.close()

    async def _load_recognition(self) -> None:
        """After READY: build the recognition stages in a thread, then swap them in; a failure ends the daemon."""
        t0 = time.monotonic()
        done: Future = Future()

        def load() -> None:
            if not done.set_running_or_notify_cancel():  # the daemon stopped before the thread ran
                return
            try:
                done.set_result([build_recognition(b.cfg, next(s for s in b.pipeline.stages if s.name == "arm"))
                                 for b in self.bindings])
            except BaseException as e:
                done.set_exception(e)

        # A daemon thread, not the loop's executor: a stop while the models load does not wait for them.
        threading.Thread(target=load, name="recognition-loading", daemon=True).start()
        try:
            built = await asyncio.wrap_future(done)
        except Exception as e:
            raise RuntimeError(f"recognition models failed to load: {type(e).__name__}: {e}") from e
        for binding, stages in zip(self.bindings, built, strict=True):
            binding.install(stages)
        log.info("recognition models loaded %.2f s after READY", time.monotonic() - t0)
        await self.stop_event.wait()

    async def _child_ready(self, child: RecognitionProcess) -> None:
        t0 = time.monotonic()
        await child.wait_ready()
        log.info("recognition process %d ready: models loaded %.2f s after its start", child.pid,
                 time.monotonic() - t0)

    async def _supervise(self, child: RecognitionProcess) -> None:
        """The recognition process: until its models are in (a first start that fails ends the daemon); when it
        dies, its frames in flight are lost frames of their bindings, and it starts again after a pause."""
        pause = RESTART_PAUSE_S
        while True:
            try:
                await self._child_ready(child)
            except RuntimeError as e:
                if child.starts == 1:
                    raise
                log.error("recognition process failed to start again (%s); retrying in %.1f s", e, pause)
            else:
                pause = RESTART_PAUSE_S
                while not child.died.done():
                    await asyncio.wait([child.died], timeout=1.0)
                    if child.hung():  # alive but answering nothing: a deadlock is a death too
                        log.error("recognition process %d answered no frame for %.0f s: killing it", child.pid,
                                  HUNG_S)
                        child.kill()
                code = child.died.result()
                if child.closing:  # the daemon stops it
                    return
                log.error("recognition process %d exited with %s; starting it again (bindings keep commanding the "
                          "arm, the gripper holds; HandState says loading meanwhile)", child.pid, code)
            await asyncio.sleep(pause)
            pause = min(2 * pause, 5.0)  # a child that dies at once does not spin
            child.start()

    async def _guard(self, binding: BindingRuntime, idle_period: float) -> None:
        """Last resort: whatever escapes a binding's loop restarts that binding with fresh stage state."""
        where = f"{binding.cfg.sensor_id}->{binding.cfg.robot_id}"
        while True:
            try:
                await binding.run(idle_period)
            except Exception as e:
                log.error("binding %s: %s: %s; restarting it with fresh stage state", where, type(e).__name__, e,
                          exc_info=True)
                await asyncio.sleep(RESTART_PAUSE_S)
                try:
                    await binding.restart()
                except Exception as e2:  # e.g. a model file gone: try again after the pause
                    log.error("binding %s: restart failed (%s: %s)", where, type(e2).__name__, e2)
                else:
                    log.warning("binding %s: restarted (%d restarts)", where, binding.failures.restarts)

    async def _status_loop(self, pub: Publisher) -> None:
        while True:
            await asyncio.sleep(self.config.status_period_s)
            try:
                pub.put(self.status())
            except Exception as e:  # a Status that cannot be built or sent must not end the daemon
                log.error("status not published (%s: %s)", type(e).__name__, e)

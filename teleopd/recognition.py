"""Recognition in a child process: every binding's hand and gesture stages, off the daemon's interpreter.

The daemon's Python is bound to one core by the GIL; the recognition stages (hand crop + CNN + filter,
gesture motion image + MCCNN) are most of a frame's CPU. `RecognitionProcess` runs them in one child
(`python -m teleopd.recognition FD`) so they take the second core and never hold the GIL the command
path needs. The parent keeps the command path (user → arm → JointCommand), pairing, every publication
and the GripperCommand; the child gets, per frame, the controlling body's joints and the depth image in
a shared-memory slot of its binding (a memfd: one per binding, since at most one frame of a binding is in
the child at a time), runs the stages, batching every binding's due CNN input (teleopd.batching), and
sends back the messages to publish, the hand result, the gesture actions and the stage times.

Lifecycle: the child ignores SIGTERM and SIGINT (systemd and a terminal signal the whole group; the
daemon stops it in order), exits when told to or when the daemon's end of the socket closes, and dies
with the daemon (PR_SET_PDEATHSIG). A child that dies is counted and started again; its frame in flight
is a lost frame of its binding, and the gripper holds its state meanwhile.
"""

from __future__ import annotations

import asyncio
import ctypes
import gc
import logging
import mmap
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.reduction import recv_handle, send_handle

import numpy as np

from .config import Config
from .isolation import StageError
from .messages import JOINT_NAMES
from .pipeline import Frame

__all__ = ["ChildDied", "Hand", "RecognitionProcess", "Recognized", "RemoteError", "frame_job", "serve",
           "write_depth"]

log = logging.getLogger("teleopd.recognition")

STOP_WAIT_S = 5.0  # a child that does not exit this long after being told is killed
HUNG_S = 5.0  # a child that answers no frame for this long while frames wait for it is killed (and restarted)
NICE = 5  # the child's niceness above the daemon's: on a busy host the command path gets the core first
STAGES = ("hand", "gesture")  # what runs in the child


class ChildDied(RuntimeError):
    """The recognition process ended while a frame was in it."""


class RemoteError(Exception):
    """A stage's exception in the child, by type name and text (the traceback is in the text)."""


@dataclass(frozen=True)
class Hand:
    """What the gripper takes from the hand stage (teleopd.stages.hand.HandResult, without importing its models)."""

    filtered: str
    p_closed: float
    raw: str


@dataclass
class Recognized:
    """A frame's recognition as the child sends it back."""

    outputs: list[tuple[str, dict]]  # in the order the stages emitted them
    hand: Hand | None
    actions: list[str]  # the gesture stage's bound actions, for the arm
    times_ms: dict[str, float]  # stage name -> its time (batched passes included)
    status: dict  # the stages' Status fields after this frame
    error: tuple[str, str, str] | None  # (stage, kind, text) of the stage that raised; the outputs before it stand

    def stage_error(self) -> StageError | None:
        """The child's stage failure as the parent counts it (kind "<stage>.<ExceptionType>")."""
        if self.error is None:
            return None
        stage, kind, text = self.error
        error = StageError(stage, RemoteError(text))
        error.kind = kind
        return error


class RecognitionProcess:
    """The parent's handle on the child: start, frames in, results out as asyncio futures, death noticed."""

    def __init__(self, config: Config, loop: asyncio.AbstractEventLoop):
        self._config = config
        self._loop = loop
        self.pid: int | None = None
        self.state = "stopped"  # starting -> ready -> (died -> starting ...) -> stopped
        self.starts = 0
        self.exit_codes: list[int] = []  # of the children that died, in order
        self._proc: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._pending: dict[int, asyncio.Future] = {}
        self._sent_s: dict[int, float] = {}  # job -> when it was sent
        self._next_job = 0
        self._slots: dict[int, tuple[mmap.mmap, int]] = {}  # binding -> (mapping, bytes)
        self._ready: asyncio.Future | None = None
        self.died: asyncio.Future | None = None  # set (with the exit code) when the current child ends
        self.batches = 0  # the child's batched runs and the frames in them, over every child so far
        self.frames = 0
        self._counted = (0, 0)  # the current child's own totals at its latest answer
        self._closing = False

    @property
    def ready(self) -> bool:
        return self.state == "ready"

    @property
    def closing(self) -> bool:
        """Whether the daemon is stopping it (its end is then no death)."""
        return self._closing

    def start(self) -> None:
        """Spawn a child and send it the config (from the loop thread: PR_SET_PDEATHSIG follows the spawner)."""
        if self._closing:
            raise RuntimeError("recognition process is shut down")
        parent, child = socket.socketpair()
        # The child imports what this process imports, however it was launched (a venv, a wrapper adding a site
        # directory, a checkout): its import path is this one's.
        path = os.pathsep.join(p or os.getcwd() for p in sys.path)
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": path}
        self._proc = subprocess.Popen([sys.executable, "-m", "teleopd.recognition", str(child.fileno()),
                                       str(os.getpid())], pass_fds=[child.fileno()], env=env)
        child.close()
        self.pid = self._proc.pid
        self.starts += 1
        self.state = "starting"
        self._conn = Connection(parent.detach())
        self._slots = {}
        self._counted = (0, 0)
        self._ready = self._loop.create_future()
        self.died = self._loop.create_future()
        self._conn.send(self._config)
        threading.Thread(target=self._read, args=(self._conn, self._proc), name="recognition-reader",
                         daemon=True).start()

    async def wait_ready(self) -> None:
        """Until the child has loaded its models; RuntimeError naming why if it could not."""
        await asyncio.shield(self._ready)

    def submit(self, binding: int, frame: Frame) -> asyncio.Future:
        """Send one frame's recognition to the child; the future gets a Recognized (or ChildDied)."""
        job = self._next_job
        self._next_job += 1
        if frame.depth is not None:
            write_depth(self._slot(binding, frame.depth.nbytes), frame.depth)
        future = self._loop.create_future()
        self._pending[job] = future
        self._sent_s[job] = time.monotonic()
        try:
            self._conn.send(("frame", binding, job, frame_job(frame)))
        except OSError as e:  # the child is gone: its reader thread reports the death
            self._pending.pop(job)
            future.set_exception(ChildDied(f"recognition process unreachable ({e})"))
        return future

    def hung(self) -> bool:
        """Whether a frame has waited for the child longer than HUNG_S."""
        return bool(self._sent_s) and time.monotonic() - min(self._sent_s.values()) > HUNG_S

    def kill(self) -> None:
        """End the current child at once (its death is then noticed and counted as any other)."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()

    def reset(self, binding: int) -> None:
        """Fresh recognition state for one binding (it restarted)."""
        if self.ready:
            try:
                self._conn.send(("reset", binding))
            except OSError:
                pass

    def _slot(self, binding: int, size: int) -> mmap.mmap:
        slot = self._slots.get(binding)
        if slot is None or slot[1] < size:
            fd = os.memfd_create(f"teleopd-depth-{binding}", os.MFD_CLOEXEC)
            try:
                os.ftruncate(fd, size)
                mapping = mmap.mmap(fd, size)
                self._conn.send(("slot", binding, size))
                send_handle(self._conn, fd, self.pid)
            finally:
                os.close(fd)
            if slot is not None:
                try:
                    slot[0].close()
                except BufferError:  # a view of it still lives: the collector unmaps it
                    pass
            slot = self._slots[binding] = (mapping, size)
        return slot[0]

    def _read(self, conn: Connection, proc: subprocess.Popen) -> None:
        """The reader thread: every message from the child onto the loop; at EOF, the child's end."""
        try:
            while True:
                self._loop.call_soon_threadsafe(self._dispatch, conn.recv())
        except (EOFError, OSError):
            pass
        except Exception as e:  # a message that does not unpickle: the child is not to be trusted any more
            log.error("recognition process %d sent a bad message (%s: %s): stopping it", proc.pid, type(e).__name__, e)
            proc.kill()
        code = proc.wait()
        try:
            self._loop.call_soon_threadsafe(self._ended, proc, code)
        except RuntimeError:  # the loop is closed: the daemon is gone already
            pass

    def _dispatch(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == "done":
            batches, frames = msg[3]
            self.batches += batches - self._counted[0]
            self.frames += frames - self._counted[1]
            self._counted = (batches, frames)
            self._sent_s.pop(msg[1], None)
            future = self._pending.pop(msg[1], None)
            if future is not None and not future.done():
                future.set_result(msg[2])
        elif kind == "ready":
            self.state = "ready"
            if not self._ready.done():
                self._ready.set_result(None)
        elif kind == "failed" and not self._ready.done():
            self._ready.set_exception(RuntimeError(msg[1]))

    def _ended(self, proc: subprocess.Popen, code: int) -> None:
        if proc is not self._proc:
            return
        self.state = "stopped" if self._closing else "died"
        if not self._closing:
            self.exit_codes.append(code)
        for future in self._pending.values():
            if not future.done():
                future.set_exception(ChildDied(f"recognition process exited with {code}"))
        self._pending.clear()
        self._sent_s.clear()
        if not self._ready.done():
            self._ready.set_exception(RuntimeError(f"recognition process exited with {code} before it was ready"))
        if not self.died.done():
            self.died.set_result(code)
        for mapping, _ in self._slots.values():
            mapping.close()
        self._slots = {}

    def close(self) -> None:
        """Tell the child to stop, wait for it (kill it if it hangs); pending frames are cancelled."""
        self._closing = True
        proc, conn = self._proc, self._conn
        if proc is None:
            return
        try:
            conn.send(("stop",))
        except OSError:
            pass
        try:
            proc.wait(timeout=STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            log.warning("recognition process %d did not stop in %.0f s: killed", proc.pid, STOP_WAIT_S)
            proc.kill()
            proc.wait()
        conn.close()
        for future in self._pending.values():
            future.cancel()
        self._pending.clear()
        self.state = "stopped"

    def status(self) -> dict:
        return {"recognition_process_state": self.state, "recognition_process_pid": self.pid,
                "recognition_process_restarts": max(self.starts - 1, 0),
                "recognition_process_exits": list(self.exit_codes[-8:])}


def write_depth(slot: mmap.mmap, depth: np.ndarray) -> None:
    """Copy a depth image into a binding's shared slot (the one copy the hand-off costs)."""
    np.copyto(np.frombuffer(slot, dtype="<u2", count=depth.size).reshape(depth.shape), depth)


def frame_job(frame: Frame) -> tuple:
    """What the child needs of a frame besides its depth image: ids, clocks, the controlling body's joints as one
    (20, 3) array, the intrinsics and the depth image's shape (None: no depth)."""
    joints = None
    if frame.body_id is not None:
        body = frame.bodies[frame.body_id]
        joints = np.array([body[name] for name in JOINT_NAMES], dtype=np.float64)
    shape = None if frame.depth is None else frame.depth.shape
    return (frame.sensor_id, frame.seq, frame.stamp_ns, frame.recv_ns, frame.now_s, frame.body_id, joints,
            frame.intrinsics, shape)


# --- the child ---


class _Actions:
    """Stands in for the arm stage in the child: the gesture stage's actions, collected for the parent."""

    def __init__(self) -> None:
        self.taken: list[str] = []

    def apply(self, action: str) -> None:
        self.taken.append(action)


def _build(config: Config, index: int, actions: _Actions) -> list:
    from .stages import build_recognition

    built = build_recognition(config.bindings[index], actions)
    return [built[name] for name in STAGES if name in built]


def _warm_up(config: Config, frames: int = 75) -> None:
    """Run throwaway copies of the stages on synthetic frames, two bindings in lockstep: the first calls into the
    inference runtime (one frame's and a batched pass) are slow, and should not be the first real frames' delay."""
    from .batching import run_lockstep

    intrinsics = {"fx": 580.0, "fy": 580.0, "cx": 319.5, "cy": 239.5}
    spare = [_build(config, i % len(config.bindings), _Actions()) for i in range(max(2, len(config.bindings)))]
    for k in range(frames):
        # A body 2 m away, its joints down a line from the head, the right hand raised and circling at 1.5 m.
        joints = {name: np.array([0.02 * (i % 4) - 0.03, -0.6 + 0.08 * i, 2.0]) for i, name in enumerate(JOINT_NAMES)}
        joints["hand_right"] = np.array([-0.22 + 0.1 * np.sin(k / 4), -0.14 + 0.1 * np.cos(k / 4), 1.5])
        depth = np.full((480, 640), 3000, dtype=np.uint16)
        depth[40:420, 250:390] = 2000
        u, v = (int(580 * joints["hand_right"][i] / 1.5 + c) for i, c in ((0, 319.5), (1, 239.5)))
        depth[v - 12:v + 12, u - 10:u + 10] = 1500
        run_lockstep([_frame_steps(stages, _Actions(), Frame(
            sensor_id="warm-up", seq=k, stamp_ns=k * 33_333_333, recv_ns=0, now_s=0.0, bodies={1: joints},
            depth=depth, intrinsics=intrinsics, body_id=1)) for stages in spare])


def _frame_steps(stages: list, actions: _Actions, frame: Frame):
    """One frame through the child's stages, as teleopd.batching steps; a Recognized at the end."""
    outputs: list[tuple[str, dict]] = []
    times: dict[str, float] = {}
    error = None
    actions.taken = []
    for stage in stages:
        t0 = time.perf_counter()
        try:
            steps = getattr(stage, "steps", None)
            if steps is None:
                stage.run(frame)
            else:
                yield from steps(frame)
        except Exception as e:
            text = "".join(traceback.format_exception(e)).strip()
            error = (stage.name, f"{stage.name}.{type(e).__name__}", f"{type(e).__name__}: {e}\n{text}")
            frame.outputs = []
            break
        times[stage.name] = (time.perf_counter() - t0) * 1e3
        outputs += frame.outputs
        frame.outputs = []
    status: dict = {}
    for stage in stages:
        status.update(stage.status())
    hand = frame.results.get("hand")
    hand = None if hand is None else Hand(hand.filtered, float(hand.p_closed), hand.raw)
    return Recognized(outputs, hand, list(actions.taken), times, status, error)


def _die_with_parent(parent: int) -> None:
    """PR_SET_PDEATHSIG: the kernel sends SIGKILL when the daemon's spawning thread ends."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the daemon went before the line above
        raise SystemExit(0)


def serve(conn: Connection) -> None:
    """The child's loop: build the stages, then run what is waiting as one batch, until told to stop."""
    from .batching import run_lockstep

    config: Config = conn.recv()
    n = len(config.bindings)
    actions = [_Actions() for _ in range(n)]
    try:
        stages = [_build(config, i, actions[i]) for i in range(n)]
        _warm_up(config)
    except Exception as e:
        conn.send(("failed", f"recognition models failed to load: {type(e).__name__}: {e}"))
        return
    gc.freeze()  # the models and stages live as long as the process: a full collection need not scan them
    conn.send(("ready",))
    slots: dict[int, mmap.mmap] = {}
    batches = frames = 0
    while True:
        jobs: list[tuple[int, int, Frame]] = []
        msg = conn.recv()
        while True:
            kind = msg[0]
            if kind == "stop":
                return
            if kind == "slot":
                fd = recv_handle(conn)
                old = slots.pop(msg[1], None)
                if old is not None:
                    try:
                        old.close()
                    except BufferError:  # a view of it still lives: the collector unmaps it
                        pass
                slots[msg[1]] = mmap.mmap(fd, msg[2])
                os.close(fd)
            elif kind == "reset":
                stages[msg[1]] = _build(config, msg[1], actions[msg[1]])
            elif kind == "frame":
                jobs.append(_frame(msg, slots))
            if not conn.poll():
                break
            msg = conn.recv()
        results = run_lockstep([_frame_steps(stages[b], actions[b], frame) for b, _, frame in jobs])
        batches, frames = batches + bool(jobs), frames + len(jobs)
        for (_, job, _), (value, error) in zip(jobs, results):
            if error is not None:  # outside any stage: a bug here, reported as the frame's loss
                value = Recognized([], None, [], {}, {}, ("recognition", f"recognition.{type(error).__name__}",
                                                         repr(error)))
            conn.send(("done", job, value, (batches, frames)))


def _frame(msg: tuple, slots: dict[int, mmap.mmap]) -> tuple[int, int, Frame]:
    _, binding, job, (sensor_id, seq, stamp_ns, recv_ns, now_s, body_id, joints, intrinsics, shape) = msg
    depth = None
    if shape is not None:  # a view on the slot: the parent writes it again only after this frame's answer
        depth = np.frombuffer(slots[binding], dtype="<u2", count=shape[0] * shape[1]).reshape(shape)
    bodies = {} if joints is None else {body_id: dict(zip(JOINT_NAMES, joints))}
    frame = Frame(sensor_id=sensor_id, seq=seq, stamp_ns=stamp_ns, recv_ns=recv_ns, now_s=now_s, bodies=bodies,
                  depth=depth, intrinsics=intrinsics, body_id=body_id)
    return binding, job, frame


def main() -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the daemon stops this process, in order
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(int(sys.argv[2]))
    os.nice(NICE)  # recognition falls behind (frames skipped, counted) before a JointCommand waits for a core
    conn = Connection(int(sys.argv[1]))
    try:
        serve(conn)
    except (EOFError, OSError):  # the daemon is gone
        pass


if __name__ == "__main__":
    from teleopd import recognition  # the module under its own name: what it pickles, the daemon can load

    recognition.main()

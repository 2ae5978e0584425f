"""One binding's pipeline: a paired frame flows through timed stages and yields messages to publish."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Generator, Protocol

import numpy as np

from .batching import Infer
from .isolation import StageError
from .metrics import LatencyWindow


@dataclass
class Frame:
    """What one sensor frame carries through the stages; each stage adds its result."""

    sensor_id: str
    seq: int
    stamp_ns: int
    recv_ns: int  # monotonic time the skeleton arrived
    now_s: float  # monotonic seconds at processing start
    bodies: dict[int, dict[str, np.ndarray]]  # body_id -> joint -> xyz
    depth: np.ndarray | None = None  # (H, W) uint16 mm
    intrinsics: dict[str, float] | None = None
    body_id: int | None = None  # the controlling user, chosen by the arm stage's rule
    results: dict[str, Any] = field(default_factory=dict)  # stage name -> result
    outputs: list[tuple[str, dict]] = field(default_factory=list)  # (output name, message)
    withheld: frozenset[int] = frozenset()  # bodies tracked in this frame but refused as implausible
    confidence: dict[int, dict[str, float]] = field(default_factory=dict)  # body_id -> joint -> 0..1, if sent
    operator_held: int | None = None  # the engaged operator, tracked but not usable in this frame (body_id None)


class Stage(Protocol):
    """A pipeline stage: reads and extends a Frame; never raises for bad data (it was validated)."""

    name: str

    def run(self, frame: Frame) -> None: ...


class Pipeline:
    """Runs stages in order, timing each, and hands each stage's messages to `publish` as soon as it is done."""

    def __init__(self, stages: list[Stage]):
        self.stages = stages
        self.latency = {s.name: LatencyWindow() for s in stages}
        names = [s.name for s in stages]
        # The command path: every stage up to the arm's. What follows (recognition) may run elsewhere.
        self.command_path = names.index("arm") + 1 if "arm" in names else len(stages)

    def run(self, frame: Frame, publish: Callable[[list[tuple[str, dict]]], None],
            start: int = 0, stop: int | None = None) -> Frame:
        """Run stages[start:stop]. Raises StageError when one raises: the rest of the frame is dropped."""
        for stage in self.stages[start:stop]:
            t0 = time.perf_counter()
            try:
                stage.run(frame)
            except Exception as e:
                frame.outputs = []
                raise StageError(stage.name, e) from e
            self.latency[stage.name].add((time.perf_counter() - t0) * 1e3)
            if frame.outputs:
                publish(frame.outputs)
                frame.outputs = []
        return frame

    def steps(self, frame: Frame, publish: Callable[[list[tuple[str, dict]]], None],
              start: int = 0, stop: int | None = None) -> Generator[Infer, Any, Frame]:
        """`run` as a generator: a stage with `steps(frame)` yields its model inputs (teleopd.batching) to be
        batched with other bindings'; its time then includes the batched passes it waited for."""
        for stage in self.stages[start:stop]:
            t0 = time.perf_counter()
            try:
                steps = getattr(stage, "steps", None)
                if steps is None:
                    stage.run(frame)
                else:
                    yield from steps(frame)
            except Exception as e:
                frame.outputs = []
                raise StageError(stage.name, e) from e
            self.latency[stage.name].add((time.perf_counter() - t0) * 1e3)
            if frame.outputs:
                publish(frame.outputs)
                frame.outputs = []
        return frame


def bodies_from_skeleton(skeleton: dict) -> dict[int, dict[str, np.ndarray]]:
    """Decoded SkeletonFrame bodies as numpy joints."""
    return {b["body_id"]: {name: np.asarray(xyz) for name, xyz in b["joints"].items()} for b in skeleton["bodies"]}


def confidence_from_skeleton(skeleton: dict) -> dict[int, dict[str, float]]:
    """The per-joint confidence of the SkeletonFrame bodies that carry one."""
    return {b["body_id"]: b["confidence"] for b in skeleton["bodies"] if "confidence" in b}

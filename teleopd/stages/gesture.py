"""Gesture stage: online MCCNN recognition → GestureEvent and the bound action."""

from __future__ import annotations

from functools import lru_cache

from .. import messages
from ..batching import drive
from ..config import BindingConfig
from ..gesture import network
from ..gesture.recognizer import GestureRecognizer
from ..pipeline import Frame
from .arm import ArmStage


@lru_cache(maxsize=None)
def load_model(path: str) -> network.GestureNet:
    """One copy of each model per process, shared by the bindings."""
    return network.load(path)


class GestureStage:
    """Feeds the controlling user's frames to the recognizer; emits one event per gesture."""

    name = "gesture"

    def __init__(self, binding: BindingConfig, arm: ArmStage):
        self.cfg = binding.gesture
        self.arm = arm
        self.recognizer = GestureRecognizer(load_model(self.cfg.model), self.cfg)
        self._body_id: int | None = None
        self.last_label: str | None = None

    def run(self, frame: Frame) -> None:
        drive(self.steps(frame))

    def steps(self, frame: Frame):
        """run() as teleopd.batching steps: a due window's CNN pass is batched with other bindings'."""
        if frame.body_id != self._body_id:
            self.recognizer.reset()  # a motion window never mixes two users
            self._body_id = frame.body_id
        if frame.body_id is None or frame.depth is None:
            return
        joints = frame.bodies[frame.body_id]
        result = yield from self.recognizer.steps(frame.depth, frame.intrinsics, joints, frame.stamp_ns / 1e9)
        if result is None:
            return
        action = self.cfg.actions.get(result.label, "none")
        self.last_label = result.label
        self.arm.apply(action)
        frame.outputs.append(("gesture", messages.make(
            "teleop.GestureEvent", sensor_id=frame.sensor_id, seq=frame.seq, stamp_ns=frame.stamp_ns,
            body_id=frame.body_id, label=result.label, confidence=result.confidence,
            scores={k: float(v) for k, v in result.scores.items()}, action=action,
            probabilities=result.probabilities)))

    def status(self) -> dict:
        return {"last_gesture": self.last_label}

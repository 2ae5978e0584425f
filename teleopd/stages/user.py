"""User stage: which tracked body controls the arm (the rule is `safety.select_body`)."""

from __future__ import annotations

from collections import Counter

from ..mapping import ARM_JOINTS, TORSO_JOINTS
from ..pipeline import Frame
from ..safety import select_body


class UserStage:
    """Sets frame.body_id, remembering the engaged user across frames."""

    name = "user"

    def __init__(self, side: str = "right", min_joint_confidence: float = 0.0) -> None:
        self.engaged: int | None = None
        self.min_joint_confidence = min_joint_confidence
        self.joints = TORSO_JOINTS + ARM_JOINTS[side]  # what the mapping reads
        self.held: Counter[str] = Counter()  # frames the engaged operator could not be used in, by reason

    def run(self, frame: Frame) -> None:
        unsure = self._unsure(frame)
        if self.engaged is not None and (self.engaged in frame.withheld or self.engaged in unsure):
            # Hold for this frame and keep the operator engaged: control never passes to a bystander on a glitch.
            frame.body_id, frame.operator_held = None, self.engaged
            self.held["implausible" if self.engaged in frame.withheld else "low_confidence"] += 1
            return
        bodies = ({"body_id": body_id, "joints": joints} for body_id, joints in frame.bodies.items()
                  if body_id not in unsure)
        self.engaged = frame.body_id = select_body(bodies, self.engaged)

    def _unsure(self, frame: Frame) -> set[int]:
        """Bodies with a joint the mapping reads below the confidence floor (a joint left out counts as sure)."""
        floor = self.min_joint_confidence
        if floor <= 0.0 or not frame.confidence:
            return set()
        return {body_id for body_id, conf in frame.confidence.items()
                if any(conf.get(name, 1.0) < floor for name in self.joints)}

    def status(self) -> dict:
        return {"operator_held": dict(self.held)}

"""User stage: which tracked body controls the arm (the rule is `safety.select_body`)."""

from __future__ import annotations

from ..pipeline import Frame
from ..safety import select_body


class UserStage:
    """Sets frame.body_id, remembering the engaged user across frames."""

    name = "user"

    def __init__(self) -> None:
        self.engaged: int | None = None

    def run(self, frame: Frame) -> None:
        if self.engaged is not None and self.engaged in frame.withheld:
            frame.body_id = None  # the operator's body is implausible this frame: hold, keep them engaged
            return
        bodies = ({"body_id": body_id, "joints": joints} for body_id, joints in frame.bodies.items())
        self.engaged = frame.body_id = select_body(bodies, self.engaged)

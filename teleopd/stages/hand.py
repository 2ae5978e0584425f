"""Hand stage: crop + CNN + temporal filter → HandState (and the debug crop)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from .. import messages
from ..batching import Infer, drive
from ..config import BindingConfig
from ..hand.classifier import HandClassifier
from ..hand.crop import crop_hand
from ..hand.filters import CLOSED, make_filter
from ..pipeline import Frame

STATE_NAMES = {0: "open", 1: "closed"}


@lru_cache(maxsize=None)
def load_classifier(path: str) -> HandClassifier:
    """One copy of each model per process, shared by the bindings (inference is stateless)."""
    return HandClassifier.load(path or None)


@dataclass
class HandResult:
    """What the arm stage needs from the hand: the filtered state and the frame's p_closed."""

    filtered: str  # open / closed
    p_closed: float
    raw: str  # open / closed / unknown


class HandStage:
    """Classifies the controlling user's hand each frame and filters it over time."""

    name = "hand"

    def __init__(self, binding: BindingConfig):
        self.cfg = binding.hand
        self.classifier = load_classifier(self.cfg.model)
        self.classifier.check(self.cfg)
        self.filter = make_filter(self.cfg.filter, q=self.cfg.consecutive_q, threshold=self.cfg.llr_threshold,
                                  clip=self.cfg.llr_clip)
        self.joint = f"hand_{self.cfg.side}"
        self.elbow = f"elbow_{self.cfg.side}"
        self._body_id: int | None = None
        self._last_p = 0.0

    def run(self, frame: Frame) -> None:
        drive(self.steps(frame))

    def steps(self, frame: Frame):
        """run() as teleopd.batching steps: the crop goes to the CNN with every other binding's due crop."""
        if frame.body_id is None:
            return
        if frame.body_id != self._body_id:
            self.filter.reset()  # a new user starts open: nobody's grip is inherited
            self._body_id = frame.body_id
        body = frame.bodies[frame.body_id]
        joint = body[self.joint]
        if frame.depth is None:
            crop, p = None, None
        else:
            crop = crop_hand(frame.depth, frame.intrinsics, joint, self.cfg, body.get(self.elbow))
            p = (yield Infer(self.classifier.predict_many, crop.image)) if crop.ok else None
        calibrated = None if p is None else self.classifier.calibrated(p)
        uncertain = calibrated is not None and (
            max(calibrated, 1.0 - calibrated) < self.cfg.uncertain_below
            or not self.classifier.in_distribution(crop.image)
        )
        state = self.filter.update(None if uncertain else p)
        raw = "unknown" if p is None or uncertain else ("closed" if p >= 0.5 else "open")
        if p is not None:
            self._last_p = p
        filtered = STATE_NAMES[state]
        frame.results["hand"] = HandResult(filtered, self._last_p, raw)
        msg = messages.make("teleop.HandState", sensor_id=frame.sensor_id, seq=frame.seq, stamp_ns=frame.stamp_ns,
                            body_id=frame.body_id, hand=self.cfg.side, raw=raw,
                            p_closed=float(p if p is not None else self._last_p), filtered=filtered)
        if calibrated is not None:
            msg["p_closed_calibrated"] = round(calibrated, 6)
        if crop is None:
            msg["reason"] = "no_depth_frame"
        else:
            if not crop.ok:
                msg["reason"] = crop.reason
            elif uncertain:
                msg["reason"] = "uncertain"
            if crop.depth_m:
                msg["depth_m"] = round(crop.depth_m, 4)
            if crop.box is not None:
                msg["box"] = list(crop.box)
        frame.outputs.append(("hand", msg))
        if crop is not None and crop.ok and self.cfg.publish_crop != "never":
            image = crop.mono8()
            frame.outputs.append(("hand_crop", messages.make(
                "teleop.HandCrop", sensor_id=frame.sensor_id, seq=frame.seq, stamp_ns=frame.stamp_ns,
                width=image.shape[1], height=image.shape[0], encoding="mono8", data=image.tobytes(),
                box=list(crop.box))))

    def status(self) -> dict:
        return {"hand_filtered": STATE_NAMES[self.filter.state],
                "hand_model": self.classifier.path}


__all__ = ["HandStage", "HandResult", "CLOSED"]

"""Pairs depth and skeleton frames of one sensor: same seq, else nearest stamp within a tolerance."""

from __future__ import annotations

from collections import deque


class Pairer:
    """Keeps the last few depth frames and finds the partner of each skeleton frame."""

    def __init__(self, tolerance_ns: int, keep: int = 4):
        self.tolerance_ns = tolerance_ns
        self._depth: deque[dict] = deque(maxlen=keep)
        self.unpaired_depth = 0  # depth frames evicted without ever being paired

    def add_depth(self, frame: dict) -> None:
        if len(self._depth) == self._depth.maxlen and not self._depth[0].get("_paired"):
            self.unpaired_depth += 1
        self._depth.append(frame)

    def may_still_arrive(self, skeleton: dict) -> bool:
        """Whether this skeleton's own depth frame (same seq) can still come: no newer depth frame is here."""
        return not any(f["seq"] >= skeleton["seq"] for f in self._depth)

    def match(self, skeleton: dict, same_seq_only: bool = False) -> dict | None:
        """The depth frame for this skeleton, or None (the skeleton then flows alone)."""
        best, best_dt = None, None
        for frame in reversed(self._depth):  # newest first: a repeated seq pairs with its latest frame
            if frame["seq"] == skeleton["seq"]:
                best = frame
                break
            if same_seq_only:
                continue
            dt = abs(frame["stamp_ns"] - skeleton["stamp_ns"])
            if dt <= self.tolerance_ns and (best_dt is None or dt < best_dt):
                best, best_dt = frame, dt
        if best is not None:
            best["_paired"] = True
        return best

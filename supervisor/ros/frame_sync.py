"""Pair colour and depth images whose stamps agree within a slop (message_filters is not on PyPI).

Pure and clock-free: the node pushes each message with its header stamp and gets back a matched pair
when one completes. Unmatched messages older than the newest match are discarded and counted, so a
missing depth stream shows up as a growing ``dropped`` figure rather than a silent stall.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Optional


@dataclass(frozen=True)
class Pair:
    """A colour and a depth image taken together; ``stamp_s`` is the colour stamp."""

    stamp_s: float
    color: Any
    depth: Any


class FrameSync:
    """Approximate-time pairing of two streams, keeping at most ``queue_size`` unmatched of each."""

    def __init__(self, slop_s: float, queue_size: int = 5):
        if slop_s < 0:
            raise ValueError("slop_s must be >= 0")
        self.slop_s = slop_s
        self._color: deque[tuple[float, Any]] = deque(maxlen=queue_size)
        self._depth: deque[tuple[float, Any]] = deque(maxlen=queue_size)
        self.dropped = 0

    def push_color(self, stamp_s: float, msg: Any) -> Optional[Pair]:
        return self._push(self._color, self._depth, stamp_s, msg, color_first=True)

    def push_depth(self, stamp_s: float, msg: Any) -> Optional[Pair]:
        return self._push(self._depth, self._color, stamp_s, msg, color_first=False)

    def _push(self, mine: deque, other: deque, stamp_s: float, msg: Any, color_first: bool) -> Optional[Pair]:
        best = None
        for i, (t, _) in enumerate(other):
            if abs(t - stamp_s) <= self.slop_s and (best is None or abs(t - stamp_s) < abs(other[best][0] - stamp_s)):
                best = i
        if best is None:
            if len(mine) == mine.maxlen:
                self.dropped += 1
            mine.append((stamp_s, msg))
            return None
        t_other, other_msg = other[best]
        # Everything older than the match on either side can never pair any more.
        self.dropped += best + sum(1 for t, _ in mine if t <= stamp_s)
        for _ in range(best + 1):
            other.popleft()
        while mine and mine[0][0] <= stamp_s:
            mine.popleft()
        if color_first:
            return Pair(stamp_s, msg, other_msg)
        return Pair(t_other, other_msg, msg)  # the pair carries the colour stamp: detections come from it

"""The recorder's ring buffer: the last few seconds of stamped samples, bounded by time and by frame bytes.

Pure and single-threaded (supervisor/recording/window.py holds the lock). Samples are kept in arrival order;
the oldest leave once they are older than ``depth_s`` before the newest stamp, unless a pending recording
still needs them (``pin_s``), and past ``max_samples`` whatever their age, so a flood of commands cannot grow
it without limit. Frames are the only large samples: past ``max_frame_bytes`` a new frame is refused (the
caller counts it), so a flood of frames can never grow memory.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional


@dataclass(frozen=True)
class Sample:
    """One recorded input or output: ``kind`` is frame | odom | command | scene | state; a frame's
    ``camera`` names the camera that saw it (``Config.camera_sources()``)."""

    stamp_s: float
    kind: str
    value: Any
    nbytes: int = 0
    camera: str = ""


class RingBuffer:
    def __init__(self, depth_s: float, max_frame_bytes: int, max_samples: int = 200_000) -> None:
        self.depth_s = float(depth_s)
        self.max_frame_bytes = int(max_frame_bytes)
        self.max_samples = int(max_samples)
        self._samples: deque[Sample] = deque()
        self._frame_bytes = 0
        self._newest_s = -math.inf

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def frame_bytes(self) -> int:
        return self._frame_bytes

    def add(self, sample: Sample, pin_s: Optional[float] = None) -> bool:
        """Append ``sample``; False when it is a frame that would pass the byte bound (not kept)."""
        if not math.isfinite(sample.stamp_s):
            return False
        self._newest_s = max(self._newest_s, sample.stamp_s)
        self.prune(pin_s)
        if sample.nbytes and self._frame_bytes + sample.nbytes > self.max_frame_bytes:
            return False
        self._samples.append(sample)
        self._frame_bytes += sample.nbytes
        while len(self._samples) > self.max_samples:
            self._frame_bytes -= self._samples.popleft().nbytes
        return True

    def prune(self, pin_s: Optional[float] = None) -> None:
        """Drop samples older than ``depth_s`` before the newest stamp, and older than ``pin_s`` if given."""
        keep_from = self._newest_s - self.depth_s
        if pin_s is not None:
            keep_from = min(keep_from, pin_s)
        while self._samples and self._samples[0].stamp_s < keep_from:
            self._frame_bytes -= self._samples.popleft().nbytes

    def window(self, start_s: float, end_s: float) -> list[Sample]:
        """The samples stamped in ``[start_s, end_s]``, in arrival order (references, not copies)."""
        return [s for s in self._samples if start_s <= s.stamp_s <= end_s]

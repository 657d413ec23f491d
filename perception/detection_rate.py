"""Which camera frames the detector runs on, when the camera is faster than ``detector.max_rate_hz``.

A 30 Hz camera with the detector capped at 15 Hz: the detector runs on every other frame, and the
frames between are *coasted* (``Pipeline.coast``: the last tracks moved on at their velocity and
forecast from the robot's pose now), which costs about a millisecond instead of the detector's 20.
The bench measures what it does to reaction time (README, performance).

The next detection is due one period after the last *due* time, not after the last frame, so the
average rate never exceeds the cap and a camera a little slower than the cap (jitter, 15 Hz against
15 Hz) still gets every frame detected: a frame within a quarter of a period of its due time is
detected. Only a detection that produced tracks moves the due time on; a dropped or failed frame
leaves it, so the next frame is detected, and coasting never runs more than one period past the
last real measurement.
"""
from __future__ import annotations

import math
from typing import Optional


class DetectionRate:
    """``due(stamp_s) -> bool`` (run the detector on this frame?); ``detected(stamp_s)`` after it ran;
    ``reset()`` when the tracks are forgotten. ``max_rate_hz`` 0: every frame is due."""

    EARLY = 0.25  # a frame this share of a period before its due time is still detected

    def __init__(self, max_rate_hz: float = 0.0) -> None:
        if not (math.isfinite(max_rate_hz) and max_rate_hz >= 0.0):
            raise ValueError(f"max_rate_hz must be >= 0 (0: every frame), got {max_rate_hz!r}")
        self.period_s = 1.0 / max_rate_hz if max_rate_hz > 0.0 else 0.0
        self._next_s: Optional[float] = None

    def due(self, stamp_s: float) -> bool:
        return self._next_s is None or stamp_s >= self._next_s - self.EARLY * self.period_s

    def detected(self, stamp_s: float) -> None:
        if self.period_s == 0.0:
            return
        on_time = self._next_s is not None and stamp_s - self._next_s < self.period_s
        self._next_s = (self._next_s if on_time else stamp_s) + self.period_s

    def reset(self) -> None:
        self._next_s = None

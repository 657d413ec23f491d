"""The two reference supervisors of the safety benchmark: none, and a distance-only stop circle.

Both have the runner's ``supervise(requested, frame, odom, t_s) -> Cmd`` shape and a ``state``.
"""
from __future__ import annotations

import math
from typing import Optional

from perception.types import OdomSample
from sim.sensors.token_sensor import TokenFrame
from sim.world.world import Cmd, ZERO


class PassThrough:
    """No supervisor: the base gets exactly what the navigation stack asked for."""

    state = "clear"

    def __call__(self, requested: Cmd, frame: Optional[TokenFrame], odom: Optional[OdomSample],
                 t_s: float) -> Cmd:
        return requested


class StopCircle:
    """Nav2 Collision Monitor's stop zone, on tokens: zero while any detected object's centre is
    within ``radius_m`` of the robot (any class, moving or not; no prediction).

    Fail closed: zero until the first frame and odometry arrive, and when the last frame is older
    than ``timeout_s``. A stop holds until a frame comes with nothing inside the circle.
    """

    def __init__(self, radius_m: float = 1.0, timeout_s: float = 0.5) -> None:
        if not (math.isfinite(radius_m) and radius_m > 0):
            raise ValueError(f"radius_m must be positive, got {radius_m!r}")
        self.radius_m, self.timeout_s = float(radius_m), float(timeout_s)
        self.odom: Optional[OdomSample] = None
        self.frame_t_s: Optional[float] = None
        self.inside = False

    @property
    def state(self) -> str:
        if self.odom is None or self.frame_t_s is None:
            return "starting"
        return "stopped" if self.inside else "clear"

    def __call__(self, requested: Cmd, frame: Optional[TokenFrame], odom: Optional[OdomSample],
                 t_s: float) -> Cmd:
        if odom is not None:
            self.odom = odom
        if frame is not None and self.odom is not None:
            self.frame_t_s = frame.stamp_s
            o = self.odom
            self.inside = any(tok.position is not None
                              and math.hypot(tok.position[0] - o.x, tok.position[1] - o.y) < self.radius_m
                              for tok in frame.tokens)
        if self.odom is None or self.frame_t_s is None or t_s - self.frame_t_s > self.timeout_s or self.inside:
            return ZERO
        return requested

"""The two reference supervisors of the safety benchmark: none, and a distance-only stop circle.

Both have the runner's ``supervise(requested, frame, odom, t_s) -> Cmd`` shape and a ``state``.
"""
from __future__ import annotations

from typing import Optional

from pydantic import ValidationError

from perception.types import OdomSample
from policies.stop_circle import StopCircleParams, StopCirclePolicy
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
    within ``radius_m`` of the robot (any class, moving or not; no prediction): the rule, default and
    bounds of ``policies.stop_circle``, applied to the tokens without a tracker.

    Fail closed: zero until the first frame and odometry arrive, and when the last frame is older
    than ``timeout_s``. A stop holds until a frame comes with nothing inside the circle.
    """

    def __init__(self, radius_m: Optional[float] = None, timeout_s: float = 0.5) -> None:
        """``radius_m`` None: the policy's default; outside the policy's bounds: ValueError."""
        if radius_m is None:
            params = StopCircleParams()
        else:
            try:
                params = StopCircleParams(radius_m=radius_m)
            except ValidationError as err:
                raise ValueError(f"stop circle radius {radius_m!r}: {err.errors()[0]['msg']}") from None
        self.circle = StopCirclePolicy(params)
        self.radius_m, self.timeout_s = self.circle.radius_m, float(timeout_s)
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
            seen = [tok.position for tok in frame.tokens if tok.position is not None]
            self.inside = self.circle.nearest_inside(seen, (o.x, o.y)) is not None
        if self.odom is None or self.frame_t_s is None or t_s - self.frame_t_s > self.timeout_s or self.inside:
            return ZERO
        return requested

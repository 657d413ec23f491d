"""Two baselines for the benchmark: a distance-only stop circle and no supervision at all.

``stop_circle`` is Nav2 Collision Monitor's stop zone: any object (static or moving, whatever it is doing)
within ``policy.stop_circle.radius_m`` of the robot's centre -> STOP. No prediction, so it stops late for fast
objects and needlessly for objects that pass by. ``none`` always continues (the robot without us).
Both are stateless.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

from pydantic import Field

from perception.params import Params
from perception.types import Forecast, RobotState, Track, Vec2
from policies.base import Candidate, Decision, distance_now_m


class StopCircleParams(Params):
    """The ``policy.stop_circle`` section."""

    radius_m: float = Field(1.0, gt=0.0, le=20.0)


class StopCirclePolicy:
    name = "stop_circle"

    def __init__(self, params: StopCircleParams) -> None:
        self.radius_m = params.radius_m

    def reset(self) -> None:
        pass

    def contains(self, distance_m: float) -> bool:
        """The rule itself: an object strictly inside the circle."""
        return distance_m < self.radius_m

    def nearest_inside(self, positions: Sequence[Vec2], centre: Vec2) -> Optional[tuple[float, int]]:
        """The nearest of ``positions`` inside the circle round ``centre``, as (distance, index), or None.
        The simulator's token-level circle (``sim.bench.baselines``) asks it."""
        inside = [(math.hypot(p[0] - centre[0], p[1] - centre[1]), i) for i, p in enumerate(positions)]
        return min((x for x in inside if self.contains(x[0])), default=None)

    def candidates(self, tracks: Sequence[Track], forecasts: Sequence[Forecast],
                   robot: RobotState) -> list[Candidate]:
        """No prediction: its one "collision" is an object inside the circle, now."""
        inside = (Candidate(0.0, distance_now_m(t, robot), t.id, t.class_name) for t in tracks)
        return [c for c in inside if self.contains(c.distance_m)]

    def decide(self, tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState,
               candidates: Optional[Sequence[Candidate]] = None) -> Decision:
        inside = self.candidates(tracks, forecasts, robot) if candidates is None else candidates
        if inside:
            c = min(inside, key=lambda c: (c.distance_m, c.track_id))
            return Decision.stop(f"track {c.track_id} ({c.class_name}) inside the stop circle: "
                                 f"{c.distance_m:.2f} m < {self.radius_m:g} m", c.track_id, 0.0)
        return Decision.go("stop circle empty")


class NoPolicy:
    name = "none"

    def reset(self) -> None:
        pass

    def candidates(self, tracks: Sequence[Track], forecasts: Sequence[Forecast],
                   robot: RobotState) -> list[Candidate]:
        """It weighs nothing: every object is cleared, so nothing opens an episode."""
        return []

    def decide(self, tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState,
               candidates: Optional[Sequence[Candidate]] = None) -> Decision:
        return Decision.go("no supervision (policy 'none')")

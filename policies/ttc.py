"""Graded response: slow down in proportion to the time to collision, stop below a minimum (SPEC 3.5).

For every object with a predicted collision (now, at a horizon, or at its closest point of approach) the
time to collision ``t_c`` is the earliest of those. The robot needs ``t_b = v / a_max`` to brake and
covers ``d_b = v^2 / (2 a_max)`` while doing so, so both bands move out with the robot's speed:

    stop  when t_c <= stop_ttc_s + t_b, or the free distance (now - threshold) <= d_b
    slow  when t_c <  slow_ttc_s + t_b, scale = (t_c - t_stop) / (t_slow - t_stop), kept >= min_scale

The most restrictive object wins. Stateless: ``reset()`` does nothing. Objects without a predicted
collision never slow the robot (that is the paper policy's point too: no unnecessary stops).
"""
from __future__ import annotations

from typing import Optional, Sequence

from pydantic import Field

from perception.params import Params
from perception.types import Forecast, RobotState, Track
from policies.base import Candidate, Decision, distance_now_m, earliest_collision, pair_up, predicted_collisions


class TtcParams(Params):
    """The braking model and the two time bands (module docstring)."""

    max_decel_mps2: float = Field(0.8, gt=0.0, le=20.0)
    stop_ttc_s: float = Field(1.0, ge=0.0, le=60.0)
    slow_ttc_s: float = Field(4.0, gt=0.0, le=120.0)
    min_scale: float = Field(0.2, ge=0.0, le=1.0)


class TtcPolicy:
    """Time-to-collision slow-down with a stopping-distance floor."""

    name = "ttc"

    def __init__(self, params: TtcParams, threshold_m: float) -> None:
        self.max_decel_mps2 = params.max_decel_mps2
        self.stop_ttc_s = params.stop_ttc_s
        self.slow_ttc_s = params.slow_ttc_s
        self.min_scale = params.min_scale
        self.threshold_m = threshold_m

    def reset(self) -> None:
        pass

    def braking(self, robot: RobotState) -> tuple[float, float]:
        """(time_s, distance_m) the robot needs to stop from its current speed at ``max_decel_mps2``."""
        v = abs(robot.v_mps)
        # t_b = v / a ; d_b = v^2 / (2 a)
        return v / self.max_decel_mps2, v * v / (2.0 * self.max_decel_mps2)

    def candidates(self, tracks: Sequence[Track], forecasts: Sequence[Forecast],
                   robot: RobotState) -> list[Candidate]:
        """Every predicted collision: now, at a horizon, at the closest approach (what ``decide`` grades)."""
        return predicted_collisions(tracks, forecasts, robot, self.threshold_m)

    def decide(self, tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState,
               candidates: Optional[Sequence[Candidate]] = None) -> Decision:
        """(Grades each object's earliest collision itself; ``candidates`` lists the same ones and is not
        needed.)"""
        t_b, d_b = self.braking(robot)
        t_stop, t_slow = self.stop_ttc_s + t_b, self.slow_ttc_s + t_b
        best = Decision.go("no predicted collision")
        for tid, track, fc in pair_up(tracks, forecasts):
            hit = earliest_collision(track, fc, robot, self.threshold_m)
            if hit is None:
                continue
            t_c, d_c = hit
            threshold = fc.threshold_m if fc is not None else self.threshold_m
            free_m = distance_now_m(track, robot) - threshold if track is not None else 0.0
            if t_c <= t_stop or free_m <= d_b:
                return Decision.stop(f"time to collision {t_c:.2f} s <= {t_stop:.2f} s (track {tid}, "
                                     f"braking {d_b:.2f} m, free {free_m:.2f} m)", tid, t_c)
            if t_c < t_slow:
                scale = max(self.min_scale, min(1.0, (t_c - t_stop) / (t_slow - t_stop)))
                if scale < best.speed_scale:
                    best = Decision.slow(f"time to collision {t_c:.2f} s (track {tid}): scale {scale:.2f}",
                                         scale, tid, t_c)
        return best

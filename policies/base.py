"""What a policy answers (Decision) and the interface every policy keeps (Policy), plus the registry.

A policy turns one perception cycle (tracks, their forecasts, the robot) into one Decision. It is a pure
function of its inputs and, where documented, of a little state of its own (``reset()`` forgets it).
Each policy takes its own typed parameters (a ``perception.params.Params`` model defined beside it) and the
collision threshold; ``policies.registry`` builds one by name. Policies import perception's value types only,
never the supervisor.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable, Optional, Protocol, Sequence

from perception.types import Forecast, RobotState, Track


class Action(str, enum.Enum):
    """What the robot should do with the navigation stack's command."""

    CONTINUE = "continue"
    SLOW = "slow"
    STOP = "stop"


@dataclass(frozen=True)
class Decision:
    """One policy answer: the action, why, the limiting track and horizon, and the speed scale in [0, 1].

    ``speed_scale`` is 1 for CONTINUE, 0 for STOP and in [0, 1] for SLOW; anything else is a ValueError,
    so a malformed decision fails where it is built, never in the gate.
    """

    action: Action
    reason: str
    track_id: Optional[int] = None
    horizon_s: Optional[float] = None
    speed_scale: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.action, Action):
            object.__setattr__(self, "action", Action(self.action))
        s = self.speed_scale
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or not 0.0 <= s <= 1.0:
            raise ValueError(f"Decision.speed_scale must be a finite number in [0, 1], got {s!r}")
        if self.action is Action.STOP and s != 0.0:
            raise ValueError(f"a stop decision has speed_scale 0, got {s!r}")
        if self.action is Action.CONTINUE and s != 1.0:
            raise ValueError(f"a continue decision has speed_scale 1, got {s!r}")
        if self.horizon_s is not None and not math.isfinite(self.horizon_s):
            raise ValueError(f"Decision.horizon_s must be finite, got {self.horizon_s!r}")

    @classmethod
    def go(cls, reason: str = "clear") -> "Decision":
        return cls(Action.CONTINUE, reason, speed_scale=1.0)

    @classmethod
    def stop(cls, reason: str, track_id: Optional[int] = None, horizon_s: Optional[float] = None) -> "Decision":
        return cls(Action.STOP, reason, track_id, horizon_s, speed_scale=0.0)

    @classmethod
    def slow(cls, reason: str, speed_scale: float, track_id: Optional[int] = None,
             horizon_s: Optional[float] = None) -> "Decision":
        return cls(Action.SLOW, reason, track_id, horizon_s, speed_scale=float(speed_scale))

    def as_dict(self) -> dict:
        return {"action": self.action.value, "reason": self.reason, "track_id": self.track_id,
                "horizon_s": self.horizon_s, "speed_scale": self.speed_scale}


@dataclass(frozen=True, order=True)
class Candidate:
    """One predicted collision a policy's decision weighs: when (0 = now, a forecast horizon, or the time of
    the closest approach), how close, and which object. Ordered earliest first, then closest."""

    horizon_s: float
    distance_m: float
    track_id: int
    class_name: str = "unknown"
    closest_approach: bool = False  # the closest point of approach (its time may fall between horizons)


class Policy(Protocol):
    """The decision interface. Implementations: ``paper`` (default), ``ttc``, ``stop_circle``, ``none``."""

    name: str

    def decide(self, tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState,
               candidates: Optional[Sequence[Candidate]] = None) -> Decision:
        """One cycle: the tracks of this frame, their forecasts (matched by track id) and the robot.
        ``candidates``: this cycle's ``candidates(...)`` when the caller has them already (the service,
        which logs them as episodes): the decision rests on that very list, not a second computation."""

    def candidates(self, tracks: Sequence[Track], forecasts: Sequence[Forecast],
                   robot: RobotState) -> list[Candidate]:
        """The predicted collisions this policy's decision rests on, by its own rules (what it clears is not
        one): the one definition of a predicted collision, which the event log's episodes also use."""

    def reset(self) -> None:
        """Forget any state carried between cycles (back to the initial decision)."""


# ---- helpers shared by the policies -------------------------------------------------------------------


def distance_now_m(track: Track, robot: RobotState) -> float:
    """Centre-to-centre distance from the robot to the track, now (metres, ground plane)."""
    return math.hypot(track.position[0] - robot.x, track.position[1] - robot.y)


def robot_velocity(robot: RobotState) -> tuple[float, float]:
    """The robot's velocity in odom (m/s): its body-frame forward speed along its yaw."""
    return (robot.v_mps * math.cos(robot.yaw), robot.v_mps * math.sin(robot.yaw))


def closing_speed_mps(track: Track, robot: RobotState) -> float:
    """Component of the object's velocity relative to the robot along object -> robot (> 0 = approaching)."""
    dx, dy = robot.x - track.position[0], robot.y - track.position[1]
    d = math.hypot(dx, dy)
    if d < 1e-9:
        return 0.0
    rvx, rvy = robot_velocity(robot)
    # v_rel = v_obj - v_robot; closing = v_rel . u, u = (robot - obj) / |robot - obj|
    return ((track.velocity[0] - rvx) * dx + (track.velocity[1] - rvy) * dy) / d


def object_collisions(track_id: int, track: Optional[Track], forecast: Optional[Forecast], robot: RobotState,
                      default_threshold_m: float, now: bool = True, closest_approach: bool = True) -> list[Candidate]:
    """Every predicted collision of one object, as candidates.

    Now (0 s, the current distance below the threshold), every colliding prediction, and the closest point of
    approach when it collides (``closest_approach``: so a crossing between two horizons is not missed).
    ``now=False`` drops every candidate at 0 s: the current distance, a 0 s horizon, and a closest approach
    at 0 s (an object moving off is closest now: the same check seen through the forecast).
    ``default_threshold_m`` is for an object without a forecast (a forecast carries its own threshold).
    """
    threshold = forecast.threshold_m if forecast is not None else default_threshold_m
    name = track.class_name if track is not None else "unknown"
    hits: list[Candidate] = []
    if track is not None:
        d = distance_now_m(track, robot)
        if d < threshold:
            hits.append(Candidate(0.0, d, track_id, name))
    if forecast is not None:
        hits.extend(Candidate(p.horizon_s, p.distance_m, track_id, name)
                    for p in forecast.predictions if p.collision)
        if closest_approach and forecast.cpa_collision:
            hits.append(Candidate(forecast.cpa_time_s, forecast.cpa_distance_m, track_id, name, True))
    if not now:
        hits = [h for h in hits if h.horizon_s > 0.0]
    return hits


def predicted_collisions(tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState,
                         default_threshold_m: float, closest_approach: bool = True,
                         cleared_now: Callable[[Track], bool] = lambda track: False) -> list[Candidate]:
    """``object_collisions`` over every object (a forecast without a track too). ``cleared_now(track)``:
    the policy lets this object pass the 0 s check (the paper policy's rule 2)."""
    out: list[Candidate] = []
    for tid, track, fc in pair_up(tracks, forecasts):
        now = track is None or not cleared_now(track)
        out.extend(object_collisions(tid, track, fc, robot, default_threshold_m, now, closest_approach))
    return out


def earliest_collision(track: Optional[Track], forecast: Optional[Forecast], robot: RobotState,
                       default_threshold_m: float, now: bool = True,
                       closest_approach: bool = True) -> Optional[tuple[float, float]]:
    """The earliest of ``object_collisions`` as (horizon_s, distance_m), or None."""
    hits = object_collisions(-1, track, forecast, robot, default_threshold_m, now, closest_approach)
    return min((h.horizon_s, h.distance_m) for h in hits) if hits else None


def pair_up(tracks: Sequence[Track], forecasts: Sequence[Forecast]):
    """(track or None, forecast or None) per object id, in id order; a forecast without a track still counts."""
    by_track = {t.id: t for t in tracks}
    by_fc = {f.track_id: f for f in forecasts}
    for tid in sorted(set(by_track) | set(by_fc)):
        yield tid, by_track.get(tid), by_fc.get(tid)

"""Per-frame forecasts -> collision episodes: one per (track, horizon), open while the prediction fires.

Pure: no SQLite, no threads. The caller hands the operations to the event log. What counts as firing at a
horizon: ``0`` = the current distance is below the threshold; each colliding prediction at its horizon; a
colliding closest approach that falls between horizons counts under the next horizon up (so a crossing at
2 s shows in the 3 s row, with the CPA distance as its predicted distance). An episode keeps the minimum
predicted distance, the actual distance, speeds and heading at detection, and the most restrictive
decision taken while it was open; the navigation snapshot is attached when that decision first is a stop.
"""
from __future__ import annotations

import math
import uuid
from typing import Callable, Optional, Sequence, Union

from perception.types import Forecast, RobotState, Track
from policies.base import Action, Decision, distance_now_m, pair_up
from supervisor.events.records import EpisodeClose, EpisodeOpen, EpisodeUpdate

Op = Union[EpisodeOpen, EpisodeUpdate, EpisodeClose]
_RANK = {Action.CONTINUE: 0, Action.SLOW: 1, Action.STOP: 2}


def firing(track: Optional[Track], fc: Optional[Forecast], robot: RobotState,
           default_threshold_m: float) -> dict[float, float]:
    """{horizon_s: predicted distance} for every horizon at which this object is predicted to collide;
    ``default_threshold_m`` (the config's ``collision.threshold_m``) for an object without a forecast."""
    out: dict[float, float] = {}

    def hit(h: float, d: float) -> None:
        out[h] = min(d, out.get(h, math.inf))

    threshold = fc.threshold_m if fc is not None else default_threshold_m
    if track is not None:
        d = distance_now_m(track, robot)
        if d < threshold:
            hit(0.0, d)
    if fc is not None:
        for p in fc.predictions:
            if p.collision:
                hit(p.horizon_s, p.distance_m)
        if fc.cpa_collision:
            later = [p.horizon_s for p in fc.predictions if p.horizon_s >= fc.cpa_time_s - 1e-9]
            if later:
                h = min(later)
            elif fc.predictions:
                h = max(p.horizon_s for p in fc.predictions)
            else:
                h = round(fc.cpa_time_s, 1)
            hit(h, fc.cpa_distance_m)
    return out


class _Open:
    __slots__ = ("key", "min_m", "rank", "snap")

    def __init__(self, key: str, min_m: float, rank: int, snap: bool) -> None:
        self.key, self.min_m, self.rank, self.snap = key, min_m, rank, snap


class EpisodeTracker:
    """Remembers the open episodes and emits open / update / close operations, one frame at a time."""

    def __init__(self, new_key: Callable[[], str] = lambda: uuid.uuid4().hex) -> None:
        self._new_key = new_key
        self._open: dict[tuple[int, float], _Open] = {}

    @property
    def open_keys(self) -> list[tuple[int, float]]:
        """(track_id, horizon_s) of the episodes open now."""
        return sorted(self._open)

    def update(self, stamp_s: float, tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState,
               decision: Decision, state: str, snapshot: Callable[[], dict], threshold_m: float) -> list[Op]:
        """The operations for one frame. ``snapshot()`` is called only when a stop episode needs one;
        ``threshold_m`` is the collision threshold for an object that comes without a forecast."""
        ops: list[Op] = []
        rank = _RANK[decision.action]
        seen: set[tuple[int, float]] = set()
        for tid, track, fc in pair_up(tracks, forecasts):
            for h, d in sorted(firing(track, fc, robot, threshold_m).items()):
                k = (tid, h)
                seen.add(k)
                ep = self._open.get(k)
                if ep is None:
                    stop = decision.action is Action.STOP
                    ep = self._open[k] = _Open(self._new_key(), d, rank, stop)
                    ops.append(EpisodeOpen(
                        key=ep.key, start_s=stamp_s, horizon_s=h, track_id=tid,
                        class_name=track.class_name if track else "unknown", alive=track.alive if track else None,
                        predicted_distance_m=d, actual_distance_m=distance_now_m(track, robot) if track else None,
                        robot_speed_mps=abs(robot.v_mps), object_speed_mps=track.speed_mps if track else None,
                        object_heading_rad=track.heading_rad if track else None, decision=decision.action.value,
                        state=state, reason=decision.reason, snapshot=snapshot() if stop else None))
                    continue
                new_min = d < ep.min_m
                escalated = rank > ep.rank
                if not (new_min or escalated):
                    continue
                snap = None
                if escalated and decision.action is Action.STOP and not ep.snap:
                    snap, ep.snap = snapshot(), True
                ep.min_m = min(ep.min_m, d)
                ep.rank = max(ep.rank, rank)
                ops.append(EpisodeUpdate(ep.key, stamp_s, d if new_min else None,
                                         decision.action.value if escalated else None,
                                         state if escalated else None, snap))
        for k in [k for k in self._open if k not in seen]:
            ops.append(EpisodeClose(self._open.pop(k).key, stamp_s))
        return ops

    def close_all(self, stamp_s: float) -> list[EpisodeClose]:
        """Close every open episode (shutdown, policy change, fault)."""
        ops = [EpisodeClose(ep.key, stamp_s) for ep in self._open.values()]
        self._open.clear()
        return ops

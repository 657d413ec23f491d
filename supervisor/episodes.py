"""The policy's predicted collisions -> collision episodes: one per (track, horizon), open while it predicts one.

Pure: no SQLite, no threads. The caller hands the operations to the event log. What a predicted collision is
the policy says (``Policy.candidates``: rule 2's precedence, closest approach on or off, a stop circle's
"inside now"), so the log never disagrees with the decision: an object the policy cleared opens no episode.
Each candidate is logged at its horizon (``0`` = now); a closest approach that falls between horizons counts
under the next horizon up (so a crossing at 2 s shows in the 3 s row, with the CPA distance as its predicted
distance). An episode keeps the minimum predicted distance, the actual distance, speeds and heading at
detection, and the most restrictive decision taken while it was open; the navigation snapshot is attached
when that decision first is a stop.
"""
from __future__ import annotations

import math
import uuid
from collections import defaultdict
from typing import Callable, Iterable, Optional, Sequence, Union

from perception.types import Forecast, RobotState, Track
from policies.base import Action, Candidate, Decision, distance_now_m
from supervisor.events.records import EpisodeClose, EpisodeOpen, EpisodeUpdate

Op = Union[EpisodeOpen, EpisodeUpdate, EpisodeClose]
_RANK = {Action.CONTINUE: 0, Action.SLOW: 1, Action.STOP: 2}


def _row(c: Candidate, fc: Optional[Forecast]) -> float:
    """The horizon a candidate is logged under: its own, or for a closest approach the next one up."""
    if not c.closest_approach:
        return c.horizon_s
    horizons = [p.horizon_s for p in fc.predictions] if fc is not None else []
    later = [h for h in horizons if h >= c.horizon_s - 1e-9]
    if later:
        return min(later)
    return max(horizons) if horizons else round(c.horizon_s, 1)


def firing(candidates: Iterable[Candidate], forecasts: Sequence[Forecast]) -> dict[int, dict[float, float]]:
    """{track_id: {horizon_s: predicted distance}}: the policy's candidates by the row they are logged under."""
    by_id = {f.track_id: f for f in forecasts}
    out: dict[int, dict[float, float]] = defaultdict(dict)
    for c in candidates:
        rows = out[c.track_id]
        h = _row(c, by_id.get(c.track_id))
        rows[h] = min(c.distance_m, rows.get(h, math.inf))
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
               candidates: Iterable[Candidate], decision: Decision, state: str,
               snapshot: Callable[[], dict]) -> list[Op]:
        """The operations for one frame; ``candidates`` are the policy's (``Policy.candidates``) for it.
        ``snapshot()`` is called only when a stop episode needs one."""
        ops: list[Op] = []
        rank = _RANK[decision.action]
        seen: set[tuple[int, float]] = set()
        by_id = {t.id: t for t in tracks}
        for tid, rows in sorted(firing(candidates, forecasts).items()):
            track = by_id.get(tid)
            for h, d in sorted(rows.items()):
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

"""The papers' tracker (SPEC 3.3), kept faithful as a baseline: ``paper``.

I3P Algorithm 2: every token at t against every token at t-1; a pair matches when both are dynamic, of
the same class, |histogram peak difference| <= ``max_hist_diff`` and ``min_distance_m`` < distance <
``max_distance_m``, the distance being the 3-D Euclidean distance between the tokens' points (both papers:
"the Euclidean distance between P_t[x, y, z]"). The defaults are DeepSpatial's 0.035 m jitter floor and
I3P's 0.7 m gate (for its 0.1-0.5 s frame gaps; DeepSpatial's own gate is 0.15 m at 10 Hz). The floor is a
distance a frame, so the slowest speed it can see depends on the frame rate: 0.35 m/s at 10 Hz, 0.53 m/s at
15 Hz, 1.05 m/s at 30 Hz. The loop is greedy and keeps every pair, so a
token at t-1 can be matched by two tokens at t, and a token at t matched by several at t-1; as in the
papers' loops over ``same_token``, a later pair overwrites an earlier one for the same token at t.
Algorithms 3-5 then difference the matched pair (the printed t-1 index ``id_(t)`` is a typo: we use the
t-1 token of the pair): speed = the same 3-D distance / dt (DeepSpatial eq. 6, before the egomotion
term, which the odom frame already removes), heading = atan2(dy, dx) on the ground (I3P's +pi is a display convention,
not used), acceleration = (speed_t - speed_t-1) / dt only when both speeds exist (are non-zero).

The papers have no track identities; to return ``Track`` values we let a matched token inherit the id of
its t-1 token (the first claimant in loop order wins, so ids stay unique within a frame) and give every
other token a new id. A matched token is ``confirmed`` (it has a speed), an unmatched one ``tentative``
(a first sighting, a person standing, anything below the jitter floor): speed zero, and the pipeline's
forecaster still forecasts it, at its present position (``PipelineParams.make_forecaster``).
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

from pydantic import Field, model_validator

from perception.classes import ClassTable
from perception.params import Params
from perception.types import Token, Track, TrackState

IdGenerator = Callable[[], int]


class PaperParams(Params):
    """Gates of the papers' association (the config's ``tracker.paper``).

    ``max_gap_s``: a previous frame older than this is not compared (the papers' 0.1-0.5 s frame gap).
    """

    max_distance_m: float = Field(0.7, gt=0.0, le=10.0)
    min_distance_m: float = Field(0.035, ge=0.0, le=1.0)
    max_hist_diff: int = Field(30, ge=0, le=255)
    max_gap_s: float = Field(0.6, gt=0.0, le=10.0)

    @model_validator(mode="after")
    def _gates_ordered(self) -> "PaperParams":
        if self.min_distance_m >= self.max_distance_m:
            raise ValueError("min_distance_m must be below max_distance_m")
        return self


@dataclass(frozen=True)
class _Past:
    """What the papers keep of a token at t-1: its syntax fields."""

    id: int
    key: str
    dynamic: bool
    x: float
    y: float
    z: float
    hist_peak: int
    speed_mps: float
    first_stamp_s: float
    hits: int
    stamp_s: float        # when this token was seen (one camera: the previous frame's stamp)
    track: Track          # what it was reported as (carried on while another camera cannot see it)


def _motion(old: _Past, x: float, y: float, z: float, stamp_s: float) -> tuple[float, float, float]:
    """Speed, heading and acceleration of a token matched to ``old`` (Algorithms 3-5)."""
    dt = stamp_s - old.stamp_s
    speed = math.dist((x, y, z), (old.x, old.y, old.z)) / dt   # Algorithm 4, eq. 6: 3-D
    heading = math.atan2(y - old.y, x - old.x)                  # Algorithm 3 (without I3P's +pi)
    accel = (speed - old.speed_mps) / dt if speed != 0.0 and old.speed_mps != 0.0 else 0.0   # Algorithm 5
    return speed, heading, accel


class PaperTracker:
    """The papers' greedy frame-to-frame association and differencing, behind the ``Tracker`` protocol.

    ``assignment[i]`` is the id given to token i in the last update (None: no position).
    """

    def __init__(self, params: PaperParams = PaperParams(), classes: Optional[ClassTable] = None,
                 ids: Optional[IdGenerator] = None) -> None:
        self.params = params
        self.classes = classes if classes is not None else ClassTable()
        self._new_id: IdGenerator = ids if ids is not None else itertools.count(1).__next__
        self._past: list[_Past] = []
        self._past_stamp_s: Optional[float] = None
        self.assignment: tuple[Optional[int], ...] = ()

    def reset(self) -> None:
        self._past = []
        self._past_stamp_s = None
        self.assignment = ()

    def _same_token(self, cur: list[Token], keys: list, dyn: list[bool], past: list[_Past]) -> list[tuple[int, int]]:
        """Algorithm 2: every (i, j) pair passing all four checks, in loop order."""
        p = self.params
        same_token: list[tuple[int, int]] = []
        for i, tok in enumerate(cur):
            if not dyn[i]:
                continue
            for j, old in enumerate(past):
                if not old.dynamic or old.key != keys[i]:
                    continue
                if abs(int(tok.hist_peak) - old.hist_peak) > p.max_hist_diff:
                    continue
                d = math.dist(tok.position[:3], (old.x, old.y, old.z))       # 3-D, as both papers
                if p.min_distance_m < d < p.max_distance_m:
                    same_token.append((i, j))
        return same_token

    def _unseen(self, stamp_s: float, visible: Callable[[float, float], bool], claimed: set[int]) -> list[_Past]:
        """The previous tokens, not matched in this frame, that this frame's camera could not have seen."""
        return [old for old in self._past if old.id not in claimed and stamp_s - old.stamp_s <= self.params.max_gap_s
                and not visible(old.x, old.y)]

    def update(self, tokens: Sequence[Token], stamp_s: float,
               visible: Optional[Callable[[float, float], bool]] = None) -> list[Track]:
        """The tracks of ``tokens``. ``visible(x, y)``: could this frame's camera see that odom point? A
        previous token it could not see (another camera's) is carried on as it was, to be compared with the
        next frame that can see it; None: one camera, the papers' frame-to-frame rule."""
        if not math.isfinite(stamp_s):
            raise ValueError(f"stamp_s must be finite, got {stamp_s!r}")
        if self._past_stamp_s is not None and stamp_s < self._past_stamp_s:
            raise ValueError(f"stamp went backwards ({stamp_s} < {self._past_stamp_s}); call reset() first")
        p = self.params
        past = [old for old in self._past if 0 < stamp_s - old.stamp_s <= p.max_gap_s]

        idx = [i for i, t in enumerate(tokens) if t.position is not None
               and math.isfinite(t.position[0]) and math.isfinite(t.position[1])]
        cur = [tokens[i] for i in idx]
        keys = [self.classes.key(t.class_name) for t in cur]
        dyn = [self.classes.is_dynamic(t.class_name) for t in cur]

        # Algorithms 3-5 over the matched pairs; a later pair overwrites an earlier one for the same i.
        match: dict[int, int] = {}
        for i, j in self._same_token(cur, keys, dyn, past):
            match[i] = j
        tracks: list[Track] = []
        new_past: list[_Past] = []
        claimed: set[int] = set()
        assigned: list[Optional[int]] = [None] * len(tokens)
        for i, tok in enumerate(cur):
            x, y, z = float(tok.position[0]), float(tok.position[1]), float(tok.position[2])
            j = match.get(i)
            speed, heading, accel = (0.0, 0.0, 0.0) if j is None else _motion(past[j], x, y, z, stamp_s)
            if j is not None and past[j].id not in claimed:
                tid, first, hits = past[j].id, past[j].first_stamp_s, past[j].hits + 1
            else:
                tid, first, hits = self._new_id(), stamp_s, 1
            claimed.add(tid)
            assigned[idx[i]] = tid
            c, s = math.cos(heading), math.sin(heading)
            track = Track(
                id=tid, class_name=tok.class_name, dynamic=dyn[i], alive=self.classes.is_alive(tok.class_name),
                state=TrackState.CONFIRMED if j is not None else TrackState.TENTATIVE,
                position=(x, y), velocity=(speed * c, speed * s), accel=(accel * c, accel * s),
                covariance=(0.0, 0.0, 0.0, 0.0), hits=hits, misses=0, age_s=stamp_s - first,
                last_stamp_s=stamp_s, hist_peak=int(tok.hist_peak), z_m=float(tok.position[2]), measured=(x, y),
            )
            tracks.append(track)
            new_past.append(_Past(tid, keys[i], dyn[i], x, y, z, int(tok.hist_peak), speed, first, hits, stamp_s,
                                  track))
        if visible is not None:   # what this camera could not see goes on as it was
            carried = self._unseen(stamp_s, visible, claimed)
            tracks += [dataclasses.replace(old.track, age_s=stamp_s - old.first_stamp_s) for old in carried]
            new_past += carried
        self._past = new_past
        self._past_stamp_s = stamp_s
        self.assignment = tuple(assigned)
        return tracks

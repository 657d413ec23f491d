"""The rows the event log stores, as values the control path hands to ``EventLog.record``.

Collision episodes arrive as three operations on one row (open, update, close) keyed by a unique
``key``; everything else (state transitions, faults, config changes, rejected commands) is one ``LogEvent``.
The ``collision`` property tells the log's queue which rows it must keep when it is full.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional


@dataclass(frozen=True)
class EpisodeOpen:
    """A predicted collision of one track at one horizon fired for the first time."""

    key: str
    start_s: float
    horizon_s: float
    track_id: int
    class_name: str
    alive: Optional[bool]
    predicted_distance_m: float
    actual_distance_m: Optional[float]
    robot_speed_mps: float
    object_speed_mps: Optional[float]
    object_heading_rad: Optional[float]
    decision: str
    state: str
    reason: str
    snapshot: Optional[dict] = None
    recording: Optional[str] = None  # the MCAP file the recorder will write around it (None: not recorded)
    collision = True


@dataclass(frozen=True)
class EpisodeUpdate:
    """The episode is still firing: a new minimum distance and/or an escalated decision (with snapshot)."""

    key: str
    stamp_s: float
    predicted_distance_m: Optional[float] = None
    decision: Optional[str] = None
    state: Optional[str] = None
    snapshot: Optional[dict] = None
    collision = True


@dataclass(frozen=True)
class EpisodeClose:
    """The prediction stopped firing (or the supervisor shut down) at ``end_s``."""

    key: str
    end_s: float
    collision = True


#: Kinds of ``LogEvent`` (the event log's ``kind`` column; ``collision`` is the episodes').
KINDS = ("collision", "transition", "fault", "config", "command", "reset", "clock", "lifecycle", "retention",
         "unseen_ground")


@dataclass(frozen=True)
class LogEvent:
    """One non-episode row: ``kind`` is one of KINDS (not ``collision``), ``detail`` a JSON-ready dict."""

    kind: str
    stamp_s: float
    reason: str = ""
    detail: dict = field(default_factory=dict)
    state: Optional[str] = None
    decision: Optional[str] = None
    track_id: Optional[int] = None
    collision = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS or self.kind == "collision":
            raise ValueError(f"LogEvent.kind must be one of {KINDS[1:]}, got {self.kind!r}")

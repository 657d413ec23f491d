"""Response models of the REST API, so the OpenAPI schema says what each endpoint returns.

Snapshots from the supervisor (status, tracks, events) carry the fields documented here and may carry
more (``extra="allow"``): the schema names what clients can rely on without freezing the supervisor.
"""
from __future__ import annotations

from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class _Closed(BaseModel):
    model_config = ConfigDict(extra="forbid")


class HealthOut(_Closed):
    status: Literal["ok"] = "ok"
    version: str


class ReadyOut(_Closed):
    """Ready = fresh inputs, a loaded model and a writable event log; each check reported on its own."""

    ready: bool
    checks: dict[str, bool]
    reasons: list[str] = Field(default_factory=list)


class InputOut(_Open):
    age_s: Optional[float] = None
    rate_hz: Optional[float] = None
    count: Optional[int] = None


class StatusOut(_Open):
    """The supervisor snapshot; ``state`` is always there, the rest as the supervisor provides it.

    ``inputs`` maps camera / odom / commands to their age and measured rate; ``events`` is the event
    log's queue health; ``decision`` the policy's latest decision and its reason.
    """

    state: str
    state_since_s: Optional[float] = None
    latched: Optional[bool] = None
    policy: Optional[str] = None
    decision: Optional[dict[str, Any]] = None
    decision_counts: Optional[dict[str, int]] = None
    inputs_fresh: Optional[bool] = None
    failure: Optional[str] = None
    inputs: Optional[dict[str, InputOut]] = None
    egomotion: Optional[dict[str, Optional[float]]] = None
    frame_timings_ms: Optional[dict[str, Optional[float]]] = None
    dropped_frames: Optional[int] = None
    invalid_commands: Optional[int] = None
    open_episodes: Optional[int] = None
    last_transition: Optional[dict[str, Any]] = None
    events: Optional[dict[str, Any]] = None
    robot: Optional[dict[str, Any]] = None
    coverage: Optional[dict[str, Any]] = Field(None, description="where no camera sees: mode, limiting, view ages")
    snapshot_age_s: Optional[float] = Field(None, description="age of the snapshot served (API in its own process)")


class PredictionOut(_Open):
    """Where the track will be ``horizon_s`` ahead, the robot's predicted position, and collision?"""

    horizon_s: float
    position: list[Optional[float]]
    sigma_m: Optional[float] = None
    robot_position: Optional[list[Optional[float]]] = None
    distance_m: Optional[float] = None
    collision: bool = False


class ForecastOut(_Open):
    track_id: int
    predictions: list[PredictionOut]
    cpa_time_s: Optional[float] = None
    cpa_distance_m: Optional[float] = None
    cpa_collision: Optional[bool] = None
    threshold_m: Optional[float] = None


class TrackOut(_Open):
    """One track (the papers' syntax output: class, dynamic/alive, position, velocity, speed, heading,
    acceleration, covariance, hits/misses, age) with its forecast at each horizon."""

    id: int
    class_name: str
    dynamic: bool
    alive: Optional[bool] = None
    state: Optional[str] = None
    position: list[Optional[float]]
    velocity: Optional[list[Optional[float]]] = None
    speed_mps: Optional[float] = None
    heading_rad: Optional[float] = None
    accel_mps2: Optional[float] = None
    forecast: Optional[ForecastOut] = None


class EventOut(_Open):
    """One logged event (a collision episode, a transition, a fault, a config change)."""

    id: int
    kind: str


class EventDetailOut(EventOut):
    snapshot: Optional[Any] = None
    detail: Optional[Any] = None


class FrameOut(_Closed):
    index: int
    stamp_s: float
    offset_s: float
    camera: Optional[str] = None  # the camera that saw it (config ``cameras:``; "front" with one camera)


class FrameListOut(_Closed):
    """The frames of an episode's recording (``available`` false: none, or the quota removed it)."""

    recording: Optional[str] = None
    available: bool
    items: list[FrameOut]


class EventPage(_Closed):
    """A page of events in ascending id; pass ``next_cursor`` back as ``cursor`` for the next page."""

    items: list[EventOut]
    next_cursor: Optional[int] = None


class Stats(_Closed):
    mean: Optional[float] = None
    min: Optional[float] = None
    max: Optional[float] = None


class SummaryRow(_Closed):
    """One row of DeepSpatial Table II."""

    horizon_s: float
    count: int
    predicted_distance_m: Stats
    actual_distance_m: Stats
    robot_speed_mps: Stats
    object_speed_mps: Stats


class SummaryOut(_Closed):
    rows: list[SummaryRow]


class ResetOut(_Closed):
    reset: bool
    state: str


class FieldError(_Closed):
    field: str
    message: str


class ConfigErrorOut(_Closed):
    """A rejected configuration change: nothing was applied."""

    detail: str
    errors: list[FieldError]


class ErrorOut(_Closed):
    detail: str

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


class StatusOut(_Open):
    """The supervisor snapshot; ``state`` is always there, the rest as the supervisor provides it."""

    state: str
    time_in_state_s: Optional[float] = None
    decision: Optional[dict[str, Any]] = None
    inputs: Optional[dict[str, Any]] = None
    egomotion: Optional[dict[str, Any]] = None
    timings_ms: Optional[dict[str, Any]] = None
    dropped_frames: Optional[int] = None
    event_log: Optional[dict[str, Any]] = None


class PredictionOut(_Open):
    horizon_s: float
    position: list[Optional[float]]
    collision: bool = False
    distance_m: Optional[float] = None
    sigma_m: Optional[float] = None


class TrackOut(_Open):
    """One track with the papers' token attributes and its predicted positions."""

    id: int
    class_name: str
    dynamic: bool = True
    position: list[Optional[float]]
    velocity: Optional[list[Optional[float]]] = None
    predictions: list[PredictionOut] = Field(default_factory=list)


class EventOut(_Open):
    """One logged event (a collision episode, a transition, a fault, a config change)."""

    id: int
    kind: str


class EventDetailOut(EventOut):
    snapshot: Optional[Any] = None
    detail: Optional[Any] = None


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

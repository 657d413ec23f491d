"""What the API needs from the running supervisor, written down so the API can be built and tested alone.

The API only reads snapshots and calls these methods; the supervisor guarantees they are thread-safe and
cheap (a copy under a lock), so a slow HTTP client can never hold up the control path.
"""
from __future__ import annotations

from typing import Any, Iterator, Optional, Protocol, runtime_checkable

from supervisor.config import Config
from supervisor.status import Status

#: /ready fails once the newest snapshot is older than this (a status with ``snapshot_age_s``: the API
#: serves from its own process, and the supervisor stopped pushing).
SNAPSHOT_STALE_S = 1.0


@runtime_checkable
class EventStore(Protocol):
    """The durable event log as the API reads it (supervisor.events.reader.EventReader)."""

    def query(
        self, *, since_s: Optional[float] = None, until_s: Optional[float] = None, kind: Optional[str] = None,
        horizon_s: Optional[float] = None, class_name: Optional[str] = None, track_id: Optional[int] = None,
        after_id: Optional[int] = None, limit: int = 100,
    ) -> list[dict]:
        """Events in ascending id order, without their snapshot; ``after_id`` is the cursor."""

    def get(self, event_id: int) -> Optional[dict]:
        """One event with its ``snapshot`` and ``detail``, or None."""

    def summary(
        self, *, since_s: Optional[float] = None, until_s: Optional[float] = None,
        class_name: Optional[str] = None, track_id: Optional[int] = None,
    ) -> list[dict]:
        """DeepSpatial Table II: one row per horizon."""

    def export(self, fmt: str, **filters: Any) -> Iterator[str]:
        """The filtered events as CSV or JSON text, chunk by chunk."""


@runtime_checkable
class SupervisorHandle(Protocol):
    """The running supervisor service (supervisor.core) as the API sees it."""

    history: EventStore

    def status(self) -> Status:
        """State, decision, input ages and rates, egomotion, timings: a frozen snapshot (supervisor/status.py)."""

    def tracks(self) -> list[dict]:
        """The current tracks with their predictions, JSON-ready."""

    def config(self) -> Config:
        """The configuration in force."""

    def apply_config(self, patch: dict, source: str = "local") -> Config:
        """Deep-merge ``patch``, validate, apply atomically; ConfigError (nothing changed) when rejected,
        ConfigRefused when valid but restart-only or weakening; ``source`` is logged with the change."""

    def reset(self) -> bool:
        """Clear a latched fault; True when there was one to clear."""

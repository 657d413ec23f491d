"""The event log's file format: schema versions and their migrations, and the row <-> dict mapping.

Kept apart from the writer (supervisor/events/writer.py) so the format can be read and reviewed on its own. A
newer build migrates an older file in place; a file newer than the build is refused. ``PRAGMA user_version``
and the ``schema_version`` table (one row per migration applied) always agree.
"""
from __future__ import annotations

import json
import logging
import math
import sqlite3
import time
from pathlib import Path
from typing import Any, Callable, Optional

from perception.codec import json_safe

log = logging.getLogger(__name__)


class EventLogError(RuntimeError):
    """The event log file cannot be used (missing, unreadable, or written by a newer build)."""


SCHEMA_VERSION = 3

#: Migrations: version -> statements that bring a file from version-1 to version.
MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: (
        """CREATE TABLE IF NOT EXISTS events (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            kind TEXT NOT NULL,
            start_s REAL NOT NULL,
            end_s REAL,
            horizon_s REAL,
            track_id INTEGER,
            class_name TEXT,
            alive INTEGER,
            predicted_distance_m REAL,
            actual_distance_m REAL,
            robot_speed_mps REAL,
            object_speed_mps REAL,
            decision TEXT,
            state TEXT,
            snapshot TEXT,
            detail TEXT)""",
        "CREATE TABLE IF NOT EXISTS schema_version (version INTEGER PRIMARY KEY, applied_s REAL NOT NULL)",
    ),
    2: (
        "ALTER TABLE events ADD COLUMN object_heading_rad REAL",
        "ALTER TABLE events ADD COLUMN episode TEXT",
        "ALTER TABLE events ADD COLUMN open INTEGER NOT NULL DEFAULT 0",
        "ALTER TABLE events ADD COLUMN reason TEXT",
        "CREATE UNIQUE INDEX IF NOT EXISTS events_episode ON events(episode)",
        "CREATE INDEX IF NOT EXISTS events_kind_start ON events(kind, start_s)",
        "CREATE INDEX IF NOT EXISTS events_horizon ON events(horizon_s)",
    ),
    3: (
        # the episode's MCAP recording (supervisor/recording/): a path, which may since have left by the quota
        "ALTER TABLE events ADD COLUMN recording TEXT",
    ),
}

#: The columns ``query`` returns, in order (CSV header); ``get`` adds ``snapshot``.
COLUMNS = ("id", "kind", "start_s", "end_s", "open", "horizon_s", "track_id", "class_name", "alive",
           "predicted_distance_m", "actual_distance_m", "robot_speed_mps", "object_speed_mps",
           "object_heading_rad", "decision", "state", "reason", "recording", "detail", "has_snapshot")
SUMMARY_FIELDS = ("predicted_distance_m", "actual_distance_m", "robot_speed_mps", "object_speed_mps")


def migrate(conn: sqlite3.Connection, clock: Callable[[], float] = time.time) -> int:
    """Bring the file to SCHEMA_VERSION; return the version it had. Refuses a newer file."""
    have = conn.execute("PRAGMA user_version").fetchone()[0]
    if have > SCHEMA_VERSION:
        raise EventLogError(f"event log schema v{have} is newer than this build (v{SCHEMA_VERSION}); upgrade")
    for v in range(have + 1, SCHEMA_VERSION + 1):
        conn.execute("BEGIN IMMEDIATE")
        try:
            for stmt in MIGRATIONS[v]:
                conn.execute(stmt)
            conn.execute("INSERT OR REPLACE INTO schema_version (version, applied_s) VALUES (?, ?)", (v, clock()))
            conn.execute(f"PRAGMA user_version = {v}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        log.info("event log migrated to schema v%d", v)
    return have


def row_dict(r: sqlite3.Row, with_snapshot: bool) -> dict:
    keys = r.keys()
    d = {c: (r[c] if c in keys else None) for c in COLUMNS if c not in ("detail", "has_snapshot")}
    d["open"] = bool(d["open"]) if d["open"] is not None else False
    d["alive"] = None if d["alive"] is None else bool(d["alive"])
    d["detail"] = json.loads(r["detail"]) if "detail" in keys and r["detail"] else {}
    snap = r["snapshot"] if "snapshot" in keys else None
    d["has_snapshot"] = snap is not None
    if with_snapshot:
        d["snapshot"] = json.loads(snap) if snap else None
    return d


def where_clause(since_s=None, until_s=None, kind=None, horizon_s=None, class_name=None, track_id=None,
           after_id=None) -> tuple[str, list]:
    sql, args = [], []
    for cond, value in (("start_s >= ?", since_s), ("start_s <= ?", until_s), ("kind = ?", kind),
                        ("abs(horizon_s - ?) < 1e-6", horizon_s), ("class_name = ?", class_name),
                        ("track_id = ?", track_id), ("id > ?", after_id)):
        if value is not None:
            sql.append(cond)
            args.append(value)
    return (" WHERE " + " AND ".join(sql)) if sql else "", args


def to_json(value: Any) -> Optional[str]:
    if value is None:
        return None
    return json.dumps(json_safe(value), allow_nan=False, default=str, separators=(",", ":"))


def finite(v: Optional[float]) -> Optional[float]:
    return v if v is None or math.isfinite(v) else None


def connect(path: str, *, create: bool) -> sqlite3.Connection:
    if not create and not Path(path).exists():
        raise EventLogError(f"{path}: no event log there")
    uri = f"file:{Path(path).resolve()}?mode={'rwc' if create else 'rw'}"
    conn = sqlite3.connect(uri, uri=True, isolation_level=None, check_same_thread=False, timeout=5.0)
    conn.row_factory = sqlite3.Row
    return conn

"""The fleet's event log read back: the same calls as ``supervisor.events.reader.EventReader`` (query, get,
summary, export) over PostgreSQL, each with a ``robot`` filter, plus the robots and the recordings.

Ids are the fleet's own (``fleet.events.id``); each row also says its ``robot`` and its ``local_id`` there.
A recording is fetched from the object store on demand into a small local cache, so the robot's event-page
code (``api.event_media``: plot, frames) reads it as it reads a robot's own file.
"""
from __future__ import annotations

import hashlib
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Iterator, Optional

from psycopg.rows import dict_row

from fleet import store
from supervisor.events.reader import MAX_LIMIT, EventReader, summary_rows, summary_sql
from supervisor.events.schema import COLUMNS

#: What the fleet adds to a robot's row.
FLEET_COLUMNS = ("robot", "local_id") + COLUMNS + ("recording_status", "recording_bytes")
_SELECT = ", ".join(c for c in FLEET_COLUMNS if c != "has_snapshot") + ", snapshot IS NOT NULL AS has_snapshot"
#: A shift, for "episodes per shift": 8 h from midnight UTC (00-08, 08-16, 16-24).
SHIFT_S = 8 * 3600.0


def where(robot=None, since_s=None, until_s=None, kind=None, horizon_s=None, class_name=None, track_id=None,
          after_id=None) -> tuple[str, list]:
    sql, args = [], []
    for cond, value in (("robot = %s", robot), ("start_s >= %s", since_s), ("start_s <= %s", until_s),
                        ("kind = %s", kind), ("abs(horizon_s - %s) < 1e-6", horizon_s),
                        ("class_name = %s", class_name), ("track_id = %s", track_id), ("id > %s", after_id)):
        if value is not None:
            sql.append(cond)
            args.append(value)
    return (" WHERE " + " AND ".join(sql)) if sql else "", args


def _finite(v):
    return v if not isinstance(v, float) or math.isfinite(v) else None


class FleetReader(EventReader):
    """Reads through ``pool`` (a psycopg_pool.ConnectionPool on a read-only role) and ``recordings`` (a store)."""

    export_columns = FLEET_COLUMNS

    def __init__(self, pool, recordings, cache_dir: Optional[str] = None, cache_mb: float = 512.0) -> None:
        super().__init__("<fleet database>")
        self.pool = pool
        self.recordings = recordings
        self.cache_dir = Path(cache_dir or tempfile.mkdtemp(prefix="deepspatial-fleet-cache-"))
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.cache_bytes = int(cache_mb * 2**20)

    def _rows(self, sql: str, args) -> list[dict]:
        with self.pool.connection() as conn, conn.cursor(row_factory=dict_row) as cur:
            return cur.execute(sql, args).fetchall()

    def _check(self) -> None:
        self._rows("SELECT 1 AS ok", ())

    def query(self, *, robot=None, since_s=None, until_s=None, kind=None, horizon_s=None, class_name=None,
              track_id=None, after_id=None, limit=100, with_snapshot: bool = False) -> list[dict]:
        """Rows in ascending fleet id, filtered; page with ``after_id``."""
        if isinstance(limit, bool) or not isinstance(limit, int) or not 1 <= limit <= MAX_LIMIT:
            raise ValueError(f"limit must be an integer in [1, {MAX_LIMIT}], got {limit!r}")
        w, args = where(robot, since_s, until_s, kind, horizon_s, class_name, track_id, after_id)
        extra = ", snapshot" if with_snapshot else ""
        rows = self._rows(f"SELECT {_SELECT}{extra} FROM fleet.events{w} ORDER BY id LIMIT %s", args + [limit])
        return [self._row(r) for r in rows]

    @staticmethod
    def _row(r: dict) -> dict:
        r["detail"] = r.get("detail") or {}
        return {k: _finite(v) for k, v in r.items()}

    def get(self, event_id: int) -> Optional[dict]:
        rows = self._rows(f"SELECT {_SELECT}, snapshot FROM fleet.events WHERE id = %s", (int(event_id),))
        return self._row(rows[0]) if rows else None

    def summary(self, *, robot=None, since_s=None, until_s=None, class_name=None, track_id=None) -> list[dict]:
        """DeepSpatial Table II over the fleet (or one robot): the collision rows per horizon."""
        w, args = where(robot, since_s, until_s, "collision", None, class_name, track_id, None)
        with self.pool.connection() as conn:
            return summary_rows(conn.execute(summary_sql("fleet.events", w), args).fetchall(), _finite)

    def export(self, fmt: str = "json", *, robot=None, since_s=None, until_s=None, kind=None, horizon_s=None,
               class_name=None, track_id=None, after_id=None, limit=None) -> Iterator[str]:
        if fmt not in ("csv", "json"):
            raise ValueError(f"export format must be 'csv' or 'json', got {fmt!r}")
        self._check()
        filters = dict(robot=robot, since_s=since_s, until_s=until_s, kind=kind, horizon_s=horizon_s,
                       class_name=class_name, track_id=track_id)
        return self._export(fmt, filters, after_id, limit)

    def robots(self, *, since_s=None, until_s=None, now_s: Optional[float] = None) -> list[dict]:
        """Each robot: last seen, backlog, watermark, its events, and its collision episodes per 8 h shift
        (UTC) in the window (default: the last seven days)."""
        now_s = time.time() if now_s is None else now_s
        since_s = now_s - 7 * 86400.0 if since_s is None else since_s
        until_s = now_s if until_s is None else until_s
        robots = self._rows("SELECT name AS robot, first_seen_s, last_seen_s, backlog, shipped_through "
                            "FROM fleet.robots ORDER BY name", ())
        shifts = self._rows(
            "SELECT robot, floor(start_s / %s) * %s AS shift_start_s, count(*) AS episodes FROM fleet.events "
            "WHERE kind = 'collision' AND horizon_s IS NOT NULL AND start_s >= %s AND start_s <= %s "
            "GROUP BY 1, 2 ORDER BY 1, 2", (SHIFT_S, SHIFT_S, since_s, until_s))
        by_robot: dict[str, list] = {}
        for s in shifts:
            by_robot.setdefault(s["robot"], []).append({"shift_start_s": s["shift_start_s"], "episodes": s["episodes"]})
        for r in robots:
            r["episodes_per_shift"] = by_robot.get(r["robot"], [])
        return robots

    # -- recordings -----------------------------------------------------------------------------------------
    def recording(self, event_id: int) -> tuple[Optional[dict], Optional[bytes]]:
        """(the row, the recording's bytes from the store, or None when it has none stored)."""
        row = self.get(event_id)
        if row is None or not row.get("recording"):
            return row, None
        return row, store.get(self.recordings, row["recording"])

    def local_copy(self, key: str) -> Path:
        """The object ``key`` as a file in the cache (fetched once; the cache trimmed oldest first)."""
        # the object's own name last: the MCAP reader knows the format by its suffix
        path = self.cache_dir / f"{hashlib.sha256(key.encode()).hexdigest()[:16]}-{key.rsplit('/', 1)[-1]}"
        if not path.is_file():
            data = store.get(self.recordings, key)
            part = path.with_name(path.name + f".{os.getpid()}.part")
            part.write_bytes(data)
            os.replace(part, path)
            self._trim()
        return path

    def _trim(self) -> None:
        files = sorted((p for p in self.cache_dir.iterdir() if not p.name.endswith(".part")),
                       key=lambda p: p.stat().st_mtime)
        total = sum(p.stat().st_size for p in files)
        while files and total > self.cache_bytes:
            victim = files.pop(0)
            total -= victim.stat().st_size
            victim.unlink(missing_ok=True)


class MediaView:
    """``get(id)`` as ``api.event_media`` wants it: the row with ``recording`` a local file (from the cache)."""

    def __init__(self, reader: FleetReader) -> None:
        self.reader = reader
        self.recordings_dir = reader.cache_dir  # every recording it hands on lies in the local cache

    def get(self, event_id: int) -> Optional[dict]:
        row = self.reader.get(event_id)
        if row is not None and row.get("recording"):
            row = dict(row, recording=str(self.reader.local_copy(row["recording"])))
        return row

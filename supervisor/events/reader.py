"""Reading the event log: filtered pages, one event, DeepSpatial Table II, CSV/JSON export.

Every call opens its own short connection to the SQLite file (WAL: readers never block the writer thread,
``supervisor.events.writer.EventWriter``), so the API, the CLI and a review after the shift read while the
supervisor writes. A missing file is an ``EventLogError``, not an empty answer.
"""
from __future__ import annotations

import csv
import io
import json
import math
import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Iterator, Optional

from supervisor.events.schema import COLUMNS, SUMMARY_FIELDS, EventLogError, connect, row_dict, to_json, where_clause

MAX_LIMIT = 10000


def recordings_root(events_path, configured: Optional[str] = None) -> Path:
    """The folder of a log's episode recordings: ``recording.dir`` when set, else ``<log stem>_recordings``
    beside the log. A recording path read from the log is used only if it lies under it."""
    if configured:
        return Path(configured)
    p = Path(events_path)
    return p.with_name(p.stem + "_recordings")


def summary_sql(table: str, where: str) -> str:
    """Table II's one query over ``table`` with its ``where`` clause (SQLite's and PostgreSQL's alike)."""
    cols = ", ".join(f"avg({f}), min({f}), max({f})" for f in SUMMARY_FIELDS)
    return (f"SELECT horizon_s, count(*), {cols} FROM {table}{where} AND horizon_s IS NOT NULL "
            "GROUP BY horizon_s ORDER BY horizon_s")


def summary_rows(rows, clean=lambda v: v) -> list[dict]:
    """``summary_sql``'s rows as Table II: per horizon the count and each field's mean / min / max."""
    out = []
    for r in rows:
        d = {"horizon_s": r[0], "count": r[1]}
        for i, f in enumerate(SUMMARY_FIELDS):
            d[f] = {"mean": clean(r[2 + 3 * i]), "min": clean(r[3 + 3 * i]), "max": clean(r[4 + 3 * i])}
        out.append(d)
    return out


class EventReader:
    """Queries over one event-log file (which need not exist yet: each call checks). ``recordings_dir`` is
    ``recording.dir`` of the config that wrote it (None: the default beside the log).
    ``fleet.reader.FleetReader`` answers the same calls over the fleet's database and inherits ``export``
    (with its own columns)."""

    export_columns = COLUMNS

    def __init__(self, path, recordings_dir: Optional[str] = None) -> None:
        self.path = str(path)
        self.recordings_dir = recordings_root(path, recordings_dir)

    def _read(self) -> sqlite3.Connection:
        try:
            return connect(self.path, create=False)
        except sqlite3.Error as err:
            raise EventLogError(f"{self.path}: {err}") from None

    def query(self, *, since_s=None, until_s=None, kind=None, horizon_s=None, class_name=None, track_id=None,
              after_id=None, limit=100, with_snapshot: bool = False) -> list[dict]:
        """Rows in ascending id, filtered; page with ``after_id`` = the last id seen. Snapshots on request."""
        if isinstance(limit, bool) or not isinstance(limit, int) or not 1 <= limit <= MAX_LIMIT:
            raise ValueError(f"limit must be an integer in [1, {MAX_LIMIT}], got {limit!r}")
        where, args = where_clause(since_s, until_s, kind, horizon_s, class_name, track_id, after_id)
        with closing(self._read()) as conn:
            rows = conn.execute(f"SELECT * FROM events{where} ORDER BY id LIMIT ?", args + [limit]).fetchall()
        return [row_dict(r, with_snapshot=with_snapshot) for r in rows]

    def get(self, event_id: int) -> Optional[dict]:
        """One row with its parsed ``snapshot`` and ``detail``, or None."""
        with closing(self._read()) as conn:
            r = conn.execute("SELECT * FROM events WHERE id = ?", (int(event_id),)).fetchone()
        return None if r is None else row_dict(r, with_snapshot=True)

    def summary(self, *, since_s=None, until_s=None, class_name=None, track_id=None) -> list[dict]:
        """DeepSpatial Table II: per horizon, the episode count and mean/min/max of the four quantities."""
        where, args = where_clause(since_s, until_s, "collision", None, class_name, track_id, None)
        with closing(self._read()) as conn:
            return summary_rows(conn.execute(summary_sql("events", where), args).fetchall())

    def export(self, fmt: str = "json", *, since_s=None, until_s=None, kind=None, horizon_s=None, class_name=None,
               track_id=None, after_id=None, limit=None, page_rows: int = 500) -> Iterator[str]:
        """The filtered rows as streamed text chunks: ``csv`` (header first) or ``json`` (one array), each row
        with its navigation snapshot (CSV: a JSON column); one chunk per ``page_rows`` rows (the API reads
        small pages: each row's snapshot can be hundreds of kB)."""
        if fmt not in ("csv", "json"):
            raise ValueError(f"export format must be 'csv' or 'json', got {fmt!r}")
        self._check()  # fail now, not half way through a stream, if the file is not there
        filters = dict(since_s=since_s, until_s=until_s, kind=kind, horizon_s=horizon_s, class_name=class_name,
                       track_id=track_id)
        return self._export(fmt, filters, after_id, limit, max(1, int(page_rows)))

    def _check(self) -> None:
        self._read().close()

    def _export(self, fmt: str, filters: dict, after_id, limit, page_rows: int = 500) -> Iterator[str]:
        left = math.inf if limit is None else int(limit)
        first = True
        columns = tuple(self.export_columns) + ("snapshot",)
        yield ",".join(columns) + "\r\n" if fmt == "csv" else "["
        while left > 0:
            page = self.query(**filters, after_id=after_id, limit=int(min(page_rows, left)), with_snapshot=True)
            if not page:
                break
            left -= len(page)
            after_id = page[-1]["id"]
            if fmt == "csv":
                buf = io.StringIO()
                w = csv.writer(buf)
                for r in page:
                    w.writerow([to_json(r[c]) if c in ("detail", "snapshot") else ("" if r[c] is None else r[c])
                                for c in columns])
                yield buf.getvalue()
            else:
                text = ",\n".join(json.dumps(r, allow_nan=False) for r in page)
                yield ("\n" if first else ",\n") + text
                first = False
        if fmt == "json":
            yield "\n]\n" if not first else "]\n"

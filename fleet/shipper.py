"""The shipper: a robot's closed episodes and events (rows, navigation snapshots, recordings) into the fleet.

Exactly once, whatever kills it: every central row is keyed by (robot, local id) and inserted with
``ON CONFLICT DO NOTHING``; a recording is uploaded (a whole-object PUT under a name of its own) before the
transaction that inserts the rows pointing to it; that same transaction moves the robot's watermark
(``fleet.robots.shipped_through``: every local id up to it is shipped), so a restart resumes from the last
commit and at worst uploads one recording again, to the same key. Rows still open, or whose recording the
recorder has not written yet, are held back, and the watermark stops below them.

A database or store that is down raises a transient error; ``run`` retries it with capped exponential backoff
while the robot keeps logging locally: the backlog is the robot's own event log (bounded by its retention and
size), read one batch at a time, so the shipper's memory holds at most one batch and one recording.
"""
from __future__ import annotations

import logging
import random
import sqlite3
import threading
import time
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional
from urllib.parse import urlsplit

import obstore.exceptions
import psycopg
import psycopg_pool

from fleet import schema, store
from fleet.names import check_robot, redact
from supervisor.events.schema import EventLogError, connect

log = logging.getLogger(__name__)

#: The local columns shipped as they are (the rest: id -> local_id, recording -> the object key, JSON -> jsonb).
PLAIN = ("kind", "start_s", "end_s", "horizon_s", "track_id", "class_name", "predicted_distance_m",
         "actual_distance_m", "robot_speed_mps", "object_speed_mps", "object_heading_rad", "decision", "state",
         "reason")
_COLUMNS = ("robot", "local_id") + PLAIN + ("open", "alive", "recording", "recording_status", "recording_bytes",
                                           "snapshot", "detail", "shipped_s")
_INSERT = (f"INSERT INTO fleet.events ({', '.join(_COLUMNS)}) VALUES "
           f"({', '.join('%s::jsonb' if c in ('snapshot', 'detail') else '%s' for c in _COLUMNS)}) "
           "ON CONFLICT (robot, local_id) DO NOTHING")

#: Errors that mean "down for now": retried with backoff. Anything else is a bug or a refusal and is raised.
TRANSIENT = (psycopg.OperationalError, psycopg_pool.PoolTimeout, store.StoreError, obstore.exceptions.BaseError,
             OSError, sqlite3.OperationalError, EventLogError)


class ShipError(RuntimeError):
    """The shipper cannot start (bad URL, a robot name already in use by another log): one line naming what."""


class ShipUnreachable(ShipError):
    """The database or the store did not answer at start: fatal for ``events ship``, retried inside ``run``."""


@dataclass
class PassResult:
    shipped: int = 0      # rows inserted by this pass
    present: int = 0      # rows found already there (an earlier, killed pass; a second ship)
    held: int = 0         # rows still open or waiting for their recording
    uploaded: int = 0     # recordings uploaded
    watermark: int = 0


def check_db_url(url: str) -> str:
    if urlsplit(url).scheme not in ("postgresql", "postgres"):
        raise ShipError(f"database URL {redact(url)!r}: must be postgresql://user@host[:port]/dbname")
    return url


class Shipper:
    """Ships one robot's event log; ``open()`` first (fails fast), then ``ship_pass()`` or ``run()``."""

    def __init__(self, db_url: str, events_path: str, recordings_url: str, robot: str, *, batch_rows: int = 200,
                 max_recording_mb: float = 256.0, recording_wait_s: float = 60.0, connect_timeout_s: float = 5.0,
                 clock: Callable[[], float] = time.time) -> None:
        try:
            self.robot = check_robot(robot)
            self.store = store.open_store(recordings_url)
        except ValueError as err:
            raise ShipError(str(err)) from None
        self.db_url = check_db_url(db_url)
        self.recordings_url = recordings_url
        self.events_path = str(events_path)
        self.batch_rows = int(batch_rows)
        self.max_recording_bytes = int(max_recording_mb * 2**20)
        self.recording_wait_s = float(recording_wait_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.clock = clock
        self.pool: Optional[psycopg_pool.ConnectionPool] = None
        self.last_error: Optional[str] = None
        self.backlog = 0

    # -- start --------------------------------------------------------------------------------------------
    def open(self) -> "Shipper":
        """Reach the database (one direct connection, then the pool) and the store, migrate, register the robot.

        Every failure is a ShipError naming the URL with its first reason (never the password)."""
        try:
            with psycopg.connect(self.db_url, connect_timeout=int(self.connect_timeout_s), autocommit=True) as conn:
                schema.migrate(conn)
        except psycopg.Error as err:
            raise ShipUnreachable(f"database {redact(self.db_url)} unreachable: {_first_line(err)}") from None
        except RuntimeError as err:
            raise ShipError(f"database {redact(self.db_url)}: {err}") from None
        try:
            store.probe(self.store, self.recordings_url)
        except store.StoreError as err:
            raise ShipUnreachable(str(err)) from None
        try:
            with closing(self._local()) as local:
                created = local.execute("SELECT applied_s FROM schema_version WHERE version = 1").fetchone()
        except (EventLogError, sqlite3.Error) as err:
            raise ShipError(f"event log {self.events_path}: {err}") from None
        self.log_created_s = None if created is None else float(created[0])
        self.pool = psycopg_pool.ConnectionPool(
            self.db_url, min_size=1, max_size=2, open=False, check=psycopg_pool.ConnectionPool.check_connection,
            kwargs={"autocommit": True, "connect_timeout": int(self.connect_timeout_s)},
            name=f"ship-{self.robot}")
        try:
            self.pool.open(wait=True, timeout=self.connect_timeout_s * 2)
            self._register()
        except (psycopg.OperationalError, psycopg_pool.PoolTimeout) as err:
            self.close()
            raise ShipUnreachable(f"database {redact(self.db_url)} unreachable: {_first_line(err)}") from None
        except ShipError:
            self.close()
            raise
        return self

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close(timeout=2.0)
            self.pool = None

    def _local(self) -> sqlite3.Connection:
        try:
            return connect(self.events_path, create=False)
        except sqlite3.Error as err:
            raise EventLogError(f"{self.events_path}: {err}") from None

    def _register(self) -> None:
        now = self.clock()
        with self.pool.connection(timeout=self.connect_timeout_s * 2) as conn:
            conn.execute("INSERT INTO fleet.robots (name, log_created_s, first_seen_s, last_seen_s) "
                         "VALUES (%s, %s, %s, %s) ON CONFLICT (name) DO NOTHING",
                         (self.robot, self.log_created_s, now, now))
            have = conn.execute("SELECT log_created_s FROM fleet.robots WHERE name = %s", (self.robot,)).fetchone()[0]
        if have is not None and self.log_created_s is not None and abs(have - self.log_created_s) > 1e-3:
            raise ShipError(f"robot {self.robot!r} already ships from another event log (created at {have:.3f}, "
                            f"this one at {self.log_created_s:.3f}): give this log a robot name of its own")

    # -- one pass -----------------------------------------------------------------------------------------
    def ship_pass(self) -> PassResult:
        """Ship everything closed past the watermark, one batch per transaction; raises TRANSIENT errors."""
        res = PassResult()
        with self.pool.connection(timeout=self.connect_timeout_s * 2) as conn, closing(self._local()) as local:
            watermark = conn.execute("SELECT shipped_through FROM fleet.robots WHERE name = %s",
                                     (self.robot,)).fetchone()[0]
            cursor, held_from = watermark, None
            res.watermark = watermark
            while True:
                rows = local.execute("SELECT * FROM events WHERE id > ? ORDER BY id LIMIT ?",
                                     (cursor, self.batch_rows)).fetchall()
                if not rows:
                    break
                cursor = rows[-1]["id"]
                ready = []
                for r in rows:
                    if self._hold(r):
                        res.held += 1
                        held_from = r["id"] if held_from is None else held_from
                    else:
                        ready.append(r)
                present = {x[0] for x in conn.execute(
                    "SELECT local_id FROM fleet.events WHERE robot = %s AND local_id = ANY(%s)",
                    (self.robot, [r["id"] for r in ready])).fetchall()} if ready else set()
                todo = [r for r in ready if r["id"] not in present]
                res.present += len(ready) - len(todo)
                params = [self._params(r, res) for r in todo]  # uploads first: before the rows that point there
                mark = cursor if held_from is None else held_from - 1
                left = local.execute("SELECT count(*) FROM events WHERE id > ?", (cursor,)).fetchone()[0]
                with conn.transaction():
                    if params:
                        with conn.cursor() as cur:
                            cur.executemany(_INSERT, params)
                    self._heartbeat(conn, mark, res.held + left)
                res.shipped += len(todo)
                res.watermark = max(watermark, mark)
            self._heartbeat(conn, res.watermark, res.held)
        self.backlog = res.held
        return res

    def _heartbeat(self, conn, mark: int, backlog: int) -> None:
        conn.execute("UPDATE fleet.robots SET shipped_through = greatest(shipped_through, %s), last_seen_s = %s, "
                     "backlog = %s WHERE name = %s", (mark, self.clock(), backlog, self.robot))

    def _recording_path(self, r) -> Optional[Path]:
        if not r["recording"]:
            return None
        p = Path(r["recording"])
        if not p.is_absolute() and not p.exists():  # relative to where the supervisor ran: try beside the log
            beside = Path(self.events_path).resolve().parent / p
            p = beside if beside.exists() or Path(str(beside) + ".part").exists() else p
        return p

    def _hold(self, r) -> bool:
        """Still open, or its recording not written yet (the recorder writes after ``after_s``)."""
        if r["open"]:
            return True
        p = self._recording_path(r)
        if p is None or p.is_file():
            return False
        if Path(str(p) + ".part").exists():
            return True
        return self.clock() - float(r["end_s"] if r["end_s"] is not None else r["start_s"]) < self.recording_wait_s

    def _params(self, r, res: PassResult) -> tuple:
        key, status, nbytes = self._upload(r, res)
        return ((self.robot, r["id"]) + tuple(r[c] for c in PLAIN)
                + (bool(r["open"]), None if r["alive"] is None else bool(r["alive"]), key, status, nbytes,
                   r["snapshot"], r["detail"], self.clock()))

    def _upload(self, r, res: PassResult) -> tuple[Optional[str], str, Optional[int]]:
        """(object key, status, bytes): the recording stored, or why not (none, missing, over the quota)."""
        p = self._recording_path(r)
        if p is None:
            return None, "none", None
        if not p.is_file():
            return None, "missing: not on the robot when shipped (removed by its quota?)", None
        nbytes = p.stat().st_size
        if nbytes > self.max_recording_bytes:
            return None, (f"skipped: {nbytes / 2**20:.1f} MB is over the fleet quota of "
                          f"{self.max_recording_bytes / 2**20:g} MB per recording"), nbytes
        key = f"{self.robot}/{p.name}"
        if store.size(self.store, key) != nbytes:  # episodes of one moment share a file: upload it once
            store.put(self.store, key, p.read_bytes())
            res.uploaded += 1
        return key, "stored", nbytes

    # -- the loop -----------------------------------------------------------------------------------------
    def run(self, *, follow: bool, stop: Optional[threading.Event] = None, poll_s: float = 1.0,
            max_backoff_s: float = 30.0, on_pass: Optional[Callable[[PassResult], None]] = None) -> PassResult:
        """Pass after pass (``follow``) or until one pass completes; a transient error is a warning and a
        backoff (0.5 s doubling to ``max_backoff_s``, with jitter), never the end."""
        stop = stop or threading.Event()
        total, delay = PassResult(), 0.5
        while not stop.is_set():
            try:
                res = self.ship_pass()
            except TRANSIENT as err:
                self.last_error = _first_line(err)
                log.warning("fleet shipper (%s): %s; retrying in %.1f s", self.robot, self.last_error, delay)
                stop.wait(delay * random.uniform(0.8, 1.2))
                delay = min(delay * 2.0, max_backoff_s)
                continue
            self.last_error, delay = None, 0.5
            for f in ("shipped", "present", "uploaded"):
                setattr(total, f, getattr(total, f) + getattr(res, f))
            total.held, total.watermark = res.held, res.watermark
            if on_pass is not None:
                on_pass(res)
            if not follow:
                break
            stop.wait(poll_s)
        return total


def _first_line(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {lines[0] if lines else ''}"

"""The durable event log (SPEC 7): one SQLite file in WAL mode, written off the control path.

``record()`` only appends to a bounded in-memory queue; one writer thread drains it in batches, one
transaction per batch. A full queue drops the oldest NON-collision row first (transitions, faults, config
and command rows), then, only if the queue holds nothing else, the oldest collision operation; every drop
is counted (``health()["dropped"]``). Collision episodes are one row each, opened, updated and closed by
``supervisor.events.records`` operations; the rest are one row per ``LogEvent``.

The schema is versioned (``PRAGMA user_version`` and a ``schema_version`` table, one row per migration
applied): a newer build migrates an older file in place at ``start()``; a file newer than the build is
refused with a clear error (the format and its migrations: supervisor/events/schema.py). Retention by age
(``retention_days``) and by size (``max_size_mb``, oldest rows first) runs at start, then every
``retention_interval_s`` from the writer thread, or on ``retain()``; each pass that deletes writes a
``retention`` row, which the size pass never deletes. The writer cannot die: a row whose values SQLite cannot
hold is set aside (a ``fault`` row says so), any other exception is recorded in ``health()`` and the loop
goes on. The file is 0600 in folders it makes 0700 (supervisor/private_files.py). Reading is
``supervisor.events.reader.EventReader``'s job: its own short connections, so the API and the CLI read
while the supervisor writes. Times are seconds on the ``clock`` the log is given (epoch for real).
"""
from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections import deque
from typing import Callable, Optional

from supervisor.config import EventLogConfig
from supervisor.events.records import EpisodeClose, EpisodeOpen, EpisodeUpdate, LogEvent
from supervisor.events.schema import EventLogError, connect, finite, migrate, to_json
from supervisor.private_files import private_file

log = logging.getLogger(__name__)

_DEFAULTS = EventLogConfig()  # the writer's defaults are the config's (written once, there)

_BATCH = 256

#: SQLite's errors that belong to one row (a repeated episode key, a value it cannot bind). Any other exception
#: while a row's values are built or bound (an integer past 64 bits: OverflowError) is the row's too; the
#: remaining sqlite3 errors (a full disk, I/O, a locked file) are the file's: the whole batch fails.
_ROW_SQL_ERRORS = (sqlite3.IntegrityError, sqlite3.InterfaceError, sqlite3.DataError)


def _row_error(err: Exception) -> bool:
    return not isinstance(err, sqlite3.Error) or isinstance(err, _ROW_SQL_ERRORS)


def _describe(rejected: dict) -> str:
    err = next(iter(rejected.values()))
    return f"{type(err).__name__}: {str(err)[:200]}"


class EventWriter:
    """SQLite event log's writer thread; see the module docstring. ``EventReader`` reads the same file."""

    def __init__(self, path, *, queue_size: int = _DEFAULTS.queue_size,
                 retention_days: float = _DEFAULTS.retention_days, max_size_mb: float = _DEFAULTS.max_size_mb,
                 clock: Callable[[], float] = time.time, retention_interval_s: float = 600.0,
                 on_commit: Optional[Callable[[list[int]], None]] = None) -> None:
        """``on_commit(seqs)`` is called from the writer thread after each committed batch with the
        sequence numbers ``record`` returned for its rows: the per-row durability acknowledgement."""
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        self.path = str(path)
        self.queue_size = int(queue_size)
        self.retention_days = float(retention_days)
        self.max_size_mb = float(max_size_mb)
        self.retention_interval_s = float(retention_interval_s)
        self._clock = clock
        self._on_commit = on_commit
        self._cond = threading.Condition()
        self._coll: deque = deque()   # (seq, op) collision operations
        self._other: deque = deque()  # (seq, LogEvent)
        self._seq = 0
        self._done_seq = 0
        self._in_flight = False
        self._dropped = 0
        self._written = 0
        self._errors = 0
        self._rejected = 0
        self._last_error: Optional[str] = None
        self._retain_req = self._retain_done = 0
        self._stopping = False
        self._closed = False
        self._thread: Optional[threading.Thread] = None
        self._conn: Optional[sqlite3.Connection] = None
        self._rowid: dict[str, int] = {}  # episode key -> row id (writer thread only)

    @classmethod
    def from_config(cls, cfg: EventLogConfig, clock: Callable[[], float] = time.time, **kwargs) -> "EventWriter":
        """The writer for ``Config.events`` (path, queue size, retention); ``kwargs`` as for the constructor."""
        return cls(cfg.path, queue_size=cfg.queue_size, retention_days=cfg.retention_days,
                   max_size_mb=cfg.max_size_mb, clock=clock, **kwargs)

    # ---- lifecycle ----------------------------------------------------------------------------------------

    def start(self) -> None:
        """Open (create or migrate) the file and start the writer. Raises EventLogError if unusable."""
        if self._thread is not None:
            return
        try:
            private_file(self.path)
            conn = connect(self.path, create=True)
            # auto_vacuum only takes effect on a new file, before WAL and the first table; a no-op otherwise
            conn.execute("PRAGMA auto_vacuum = INCREMENTAL")
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = FULL")
            migrate(conn, self._clock)
            # Episodes left open by a previous run end where they were last seen.
            conn.execute("UPDATE events SET open = 0 WHERE open = 1")
            self._retain(conn)
        except (sqlite3.Error, OSError) as err:
            raise EventLogError(f"{self.path}: {err}") from None
        self._conn = conn
        self._last_retention = self._clock()
        self._thread = threading.Thread(target=self._run, name="deepspatial-eventlog", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 5.0) -> None:
        """Flush what is queued, stop the writer and close the file. Later ``record`` calls are dropped."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
        if self._thread is not None:
            self.flush(timeout_s)
            with self._cond:
                self._stopping = True
                self._cond.notify_all()
            self._thread.join(timeout_s)
        if self._conn is not None and (self._thread is None or not self._thread.is_alive()):
            self._conn.close()
            self._conn = None

    # ---- the control path's side ----------------------------------------------------------------------------

    def record(self, event) -> Optional[int]:
        """Queue one row (a LogEvent or an episode operation). Never blocks, never touches the disk.

        Returns the row's sequence number (what ``on_commit`` acknowledges), or None when it was refused at
        once (log closed, or a full queue of collisions). A queued row can still be dropped later, oldest
        first, by a full queue: only ``on_commit`` says it reached the file.
        """
        if not isinstance(event, (LogEvent, EpisodeOpen, EpisodeUpdate, EpisodeClose)):
            raise TypeError(f"EventWriter.record: not an event: {type(event).__name__}")
        with self._cond:
            if self._closed:
                self._dropped += 1
                return None
            if len(self._coll) + len(self._other) >= self.queue_size:
                if self._other:
                    self._other.popleft()          # the oldest non-collision row goes first
                elif not event.collision:
                    self._dropped += 1             # full of collisions: this row is the oldest non-collision
                    return None
                else:
                    self._coll.popleft()
                self._dropped += 1
            self._seq += 1
            (self._coll if event.collision else self._other).append((self._seq, event))
            self._cond.notify()
            return self._seq

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until everything queued before this call is committed; True if so, without write errors."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            target, errors = self._seq, self._errors
            while not (self._done_seq >= target or (not self._coll and not self._other and not self._in_flight)):
                left = deadline - time.monotonic()
                if left <= 0 or self._thread is None or not self._thread.is_alive():
                    return False
                self._cond.wait(left)
            return self._errors == errors

    def retain(self, timeout_s: float = 5.0) -> bool:
        """Run retention now (from the writer thread) and wait for it; True when done."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            if self._thread is None or not self._thread.is_alive():
                return False
            self._retain_req += 1
            want = self._retain_req
            self._cond.notify_all()
            while self._retain_done < want:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def health(self) -> dict:
        """``writable`` false (with ``last_error`` saying why) while writes fail or the writer is not running;
        ``errors`` counts failures, ``rejected`` the rows whose values SQLite could not hold (each one is
        also a ``fault`` row in the log)."""
        with self._cond:
            alive = self._thread is not None and self._thread.is_alive()
            error = self._last_error
            if error is None and not alive and not self._closed:
                error = "the event log writer is not running" if self._thread is None else \
                    "the event log writer thread has stopped"
            return {"writable": alive and not self._closed and error is None,
                    "queue_depth": len(self._coll) + len(self._other), "queue_size": self.queue_size,
                    "dropped": self._dropped, "written": self._written, "errors": self._errors,
                    "rejected": self._rejected, "last_error": error}

    # ---- writer thread ----------------------------------------------------------------------------------------

    def _take(self) -> list:
        batch = []
        while len(batch) < _BATCH and (self._coll or self._other):
            if not self._other or (self._coll and self._coll[0][0] < self._other[0][0]):
                batch.append(self._coll.popleft())
            else:
                batch.append(self._other.popleft())
        return batch

    def _run(self) -> None:
        """The writer thread: it survives any exception (recorded in ``last_error``, counted in ``errors``),
        so one bad row or one bug never ends the log for the rest of the run."""
        while True:
            try:
                if self._cycle():
                    return
            except Exception as err:  # noqa: BLE001 - the log must outlive anything one cycle meets
                log.exception("event log writer cycle failed; going on")
                self._note_error(err)
                with self._cond:
                    self._in_flight = False
                    self._cond.notify_all()
                    self._cond.wait(0.1)  # an error that repeats must not spin

    def _cycle(self) -> bool:
        """One turn of the writer: wait, write one batch, run retention when due; True when stopping."""
        conn = self._conn
        with self._cond:
            while not (self._coll or self._other or self._stopping or self._retain_req > self._retain_done):
                self._cond.wait(1.0)
                if self._clock() - self._last_retention >= self.retention_interval_s:
                    break
            batch = self._take()
            self._in_flight = bool(batch)
            stop = self._stopping and not batch
            retain_want = self._retain_req
        if batch:
            rejected = self._write(conn, batch)
            with self._cond:
                self._done_seq = max(self._done_seq, batch[-1][0])
                self._in_flight = False
                if rejected is not None:
                    self._written += len(batch) - len(rejected)
                else:
                    self._dropped += len(batch)
                self._cond.notify_all()
            if rejected is not None and self._on_commit is not None:
                try:
                    self._on_commit([seq for seq, _ in batch if seq not in rejected])
                except Exception:  # noqa: BLE001 - an observer must never stop the writer
                    log.exception("event log on_commit callback failed")
        due = self._clock() - self._last_retention >= self.retention_interval_s
        if retain_want > self._retain_done or due:
            try:
                self._retain(conn)
            except Exception as err:  # noqa: BLE001 - retention failing must not stop the writes
                self._rollback(conn)
                self._note_error(err)
            self._last_retention = self._clock()
            with self._cond:
                self._retain_done = retain_want
                self._cond.notify_all()
        return stop

    def _note_error(self, err: Exception) -> None:
        with self._cond:
            self._errors += 1
            self._last_error = f"{type(err).__name__}: {err}"
        log.error("event log write failed: %s", err)

    def _write(self, conn: sqlite3.Connection, batch: list) -> Optional[set]:
        """Write one batch in one transaction, each row under its own savepoint. Returns the sequence numbers
        of the rows set aside (values SQLite cannot hold; one ``fault`` row says so), or None when the batch
        failed as a whole (the file, not a row: a full disk, an I/O error) and nothing of it was kept."""
        opened: list[str] = []
        rejected: dict[int, BaseException] = {}
        try:
            conn.execute("BEGIN IMMEDIATE")
            for seq, ev in batch:
                conn.execute("SAVEPOINT row")
                try:
                    self._apply(conn, ev, opened)
                except Exception as err:  # noqa: BLE001 - see _row_error: one bad row must not cost its batch
                    if not _row_error(err):
                        raise
                    conn.execute("ROLLBACK TO row")
                    rejected[seq] = err
                conn.execute("RELEASE row")
            if rejected:
                self._apply(conn, self._rejection(batch, rejected), opened)
            conn.execute("COMMIT")
        except Exception as err:  # noqa: BLE001 - whatever it was, the batch is gone and the writer goes on
            self._rollback(conn)
            for key in opened:  # their rows were rolled back: a later update must not find a stale id
                self._rowid.pop(key, None)
            self._note_error(err)
            return None
        with self._cond:
            self._last_error = None
            self._rejected += len(rejected)
        if rejected:
            log.warning("event log: %d row(s) could not be stored (%s)", len(rejected), _describe(rejected))
        return set(rejected)

    def _rejection(self, batch: list, rejected: dict) -> LogEvent:
        kinds = sorted({getattr(ev, "kind", type(ev).__name__) for seq, ev in batch if seq in rejected})
        return LogEvent("fault", self._clock(), f"event log: {len(rejected)} row(s) could not be stored: "
                        f"{_describe(rejected)}", {"rejected": len(rejected), "kinds": kinds})

    @staticmethod
    def _rollback(conn: sqlite3.Connection) -> None:
        try:
            conn.execute("ROLLBACK")
        except sqlite3.Error:
            pass  # no transaction was open

    def _apply(self, conn: sqlite3.Connection, ev, opened: list) -> None:
        """One row's statement; ``opened`` collects the episode keys it gave a row id (undone on rollback)."""
        if isinstance(ev, LogEvent):
            conn.execute(
                "INSERT INTO events (kind, start_s, end_s, track_id, decision, state, reason, detail) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (ev.kind, ev.stamp_s, ev.stamp_s, ev.track_id, ev.decision, ev.state, ev.reason, to_json(ev.detail)))
        elif isinstance(ev, EpisodeOpen):
            cur = conn.execute(
                "INSERT INTO events (kind, start_s, end_s, open, episode, horizon_s, track_id, class_name, alive, "
                "predicted_distance_m, actual_distance_m, robot_speed_mps, object_speed_mps, object_heading_rad, "
                "decision, state, reason, snapshot, recording) VALUES ('collision', ?, ?, 1, ?, ?, ?, ?, ?, ?, ?, ?, ?, "
                "?, ?, ?, ?, ?, ?)",
                (ev.start_s, ev.start_s, ev.key, ev.horizon_s, ev.track_id, ev.class_name,
                 None if ev.alive is None else int(ev.alive), finite(ev.predicted_distance_m),
                 finite(ev.actual_distance_m), finite(ev.robot_speed_mps), finite(ev.object_speed_mps),
                 finite(ev.object_heading_rad), ev.decision, ev.state, ev.reason, to_json(ev.snapshot),
                 ev.recording))
            self._rowid[ev.key] = cur.lastrowid
            opened.append(ev.key)
        elif isinstance(ev, EpisodeUpdate):
            rid = self._rowid.get(ev.key)
            if rid is None:
                return  # its open was dropped
            conn.execute(
                "UPDATE events SET end_s = max(coalesce(end_s, ?), ?), "
                "predicted_distance_m = CASE WHEN ? IS NULL THEN predicted_distance_m "
                "ELSE min(coalesce(predicted_distance_m, ?), ?) END, "
                "decision = coalesce(?, decision), state = coalesce(?, state), "
                "snapshot = coalesce(snapshot, ?) WHERE id = ?",
                (ev.stamp_s, ev.stamp_s, finite(ev.predicted_distance_m), finite(ev.predicted_distance_m),
                 finite(ev.predicted_distance_m), ev.decision, ev.state, to_json(ev.snapshot), rid))
        elif isinstance(ev, EpisodeClose):
            rid = self._rowid.pop(ev.key, None)
            if rid is not None:
                conn.execute("UPDATE events SET open = 0, end_s = ? WHERE id = ?", (ev.end_s, rid))

    def _retain(self, conn: sqlite3.Connection) -> int:
        """Delete rows older than ``retention_days``, then the oldest rows while the file is over size, in one
        transaction with a ``retention`` row that says what went. The size pass never deletes ``retention``
        rows (the age pass does, once they are older than ``retention_days``): each deletion stays on record."""
        now = self._clock()
        conn.execute("BEGIN IMMEDIATE")
        by_age = conn.execute("DELETE FROM events WHERE coalesce(end_s, start_s) < ? AND open = 0",
                              (now - self.retention_days * 86400.0,)).rowcount
        by_size = 0
        limit_b = self.max_size_mb * 1024 * 1024
        while self._used_bytes(conn) > limit_b:
            deletable = conn.execute("SELECT count(*) FROM events WHERE kind != 'retention'").fetchone()[0]
            if deletable == 0:
                break
            by_size += conn.execute("DELETE FROM events WHERE id IN (SELECT id FROM events WHERE kind != 'retention' "
                                    "ORDER BY id LIMIT ?)", (max(1, deletable // 10),)).rowcount
        n = by_age + by_size
        if n:
            reason = (f"retention removed {n} row(s): {by_age} older than {self.retention_days:g} days, "
                      f"{by_size} over the {self.max_size_mb:g} MB size limit")
            self._apply(conn, LogEvent("retention", now, reason, {
                "removed": n, "by_age": by_age, "by_size": by_size, "retention_days": self.retention_days,
                "max_size_mb": self.max_size_mb}), [])
        conn.execute("COMMIT")
        if n:
            conn.executescript("PRAGMA incremental_vacuum;")  # execute() would free one page: exec runs it out
            conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            log.info("event log %s", reason)
        return n

    @staticmethod
    def _used_bytes(conn: sqlite3.Connection) -> int:
        page = conn.execute("PRAGMA page_size").fetchone()[0]
        count = conn.execute("PRAGMA page_count").fetchone()[0]
        free = conn.execute("PRAGMA freelist_count").fetchone()[0]
        return page * (count - free)

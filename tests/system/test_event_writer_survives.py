"""The event log writer cannot die (issue 28): a row SQLite cannot hold is set aside (and a fault row says so),
any exception in the writer's loop is recorded and the loop goes on, a writer that is down is not ready, and
each retention pass leaves a row that says what it deleted. Real SQLite files; /ready over real HTTP."""
from __future__ import annotations

import math
import sqlite3
import threading

import pytest

from testbed.api_live import serve, wait_for
from supervisor.events.reader import EventReader
from supervisor.events.records import EpisodeOpen, EpisodeUpdate, LogEvent
from supervisor.events.writer import EventWriter

FIVE_MB = "x" * (5 * 1024 * 1024)


def _episode(key: str, track_id: int, value: float = 0.4) -> EpisodeOpen:
    return EpisodeOpen(key, 10.0, 1.0, track_id, "person", True, value, value, value, value, value, "stop",
                       "stopped", "collision predicted", {"odom": [[10.0, value]]})


@pytest.fixture
def log(tmp_path):
    w = EventWriter(tmp_path / "events.sqlite")
    w.start()
    yield w
    w.close()


def test_a_track_id_of_2_63_is_set_aside_and_the_next_event_is_logged(log):
    log.record(_episode("big", 2**63))                      # past SQLite's signed 64 bits: OverflowError
    log.record(LogEvent("command", 11.0, "the next event"))
    assert log.flush(10.0)
    rows = EventReader(log.path).query(limit=100)
    assert [r["reason"] for r in rows if r["kind"] == "command"] == ["the next event"]
    assert not [r for r in rows if r["kind"] == "collision"]
    fault = [r for r in rows if r["kind"] == "fault"]
    assert len(fault) == 1 and "OverflowError" in fault[0]["reason"], rows
    h = log.health()
    assert h["writable"] and h["rejected"] == 1 and h["written"] == 1 and h["last_error"] is None, h
    log.record(LogEvent("command", 12.0, "and the one after"))   # the writer thread is still there
    assert log.flush(10.0) and EventReader(log.path).query(kind="command")[-1]["reason"] == "and the one after"


def test_huge_floats_and_5_mb_strings_are_logged(log):
    huge = 1.7976931348623157e308
    log.record(_episode("huge", 7, huge))
    log.record(EpisodeUpdate("huge", 11.0, -huge, snapshot={"v": [huge, -huge, math.inf, math.nan]}))
    log.record(LogEvent("fault", 12.0, FIVE_MB, {"text": FIVE_MB, "n": huge, "inf": math.inf}))
    log.record(LogEvent("command", 13.0, "the next event"))
    assert log.flush(20.0)
    reader = EventReader(log.path)
    ep = reader.query(kind="collision")[0]
    assert ep["predicted_distance_m"] == -huge and ep["actual_distance_m"] == huge
    fault = reader.query(kind="fault")[0]
    assert len(fault["reason"]) == len(FIVE_MB) and fault["detail"] == {"text": FIVE_MB, "n": huge, "inf": None}
    assert reader.query(kind="command")[0]["reason"] == "the next event"
    assert log.health()["rejected"] == 0 and log.health()["writable"]


def test_a_value_that_cannot_be_encoded_costs_only_its_own_row(log):
    class Unprintable:
        def __str__(self):
            raise RuntimeError("no text for this")

    log.record(LogEvent("command", 1.0, "before"))
    log.record(LogEvent("fault", 2.0, "bad detail", {"x": Unprintable()}))   # json's default=str raises
    log.record(LogEvent("command", 3.0, "after"))
    assert log.flush(10.0)
    reader = EventReader(log.path)
    assert [r["reason"] for r in reader.query(kind="command")] == ["before", "after"]
    assert "RuntimeError: no text for this" in reader.query(kind="fault")[0]["reason"]


def test_any_exception_in_the_writer_loop_is_recorded_and_the_loop_goes_on(tmp_path):
    fail = threading.Event()

    def clock() -> float:
        if fail.is_set():
            fail.clear()
            raise RuntimeError("clock broke once")
        return 1000.0

    log = EventWriter(tmp_path / "events.sqlite", clock=clock)
    log.start()
    try:
        fail.set()                                             # the writer's next look at the clock raises
        log.record(LogEvent("command", 1.0, "wakes the writer"))
        wait_for(lambda: log.health()["errors"] >= 1, 10.0, what="the error to be recorded")
        log.record(LogEvent("command", 2.0, "after the error"))
        assert log.flush(10.0)
        assert log._thread.is_alive() and log.health()["writable"]
        assert "after the error" in [r["reason"] for r in EventReader(log.path).query()]
    finally:
        log.close()


def test_a_writer_that_is_not_running_is_not_ready_over_http(tmp_path):
    from supervisor.config import Config
    from supervisor.build import build_service

    log = EventWriter(tmp_path / "events.sqlite")
    service = build_service(Config(), events=log)  # the log never started: no writer thread
    with serve(service) as c:
        r = c.get("/api/v1/ready")
        assert r.status_code == 503 and r.json()["checks"]["log_writable"] is False, r.text
        events = c.get("/api/v1/status").json()["events"]
        assert events["writable"] is False and "not running" in events["last_error"], events


def test_each_retention_pass_is_an_event_that_survives_the_next_pass(tmp_path):
    now = [100 * 86400.0]
    log = EventWriter(tmp_path / "r.sqlite", retention_days=1.0, max_size_mb=0.25, clock=lambda: now[0])
    log.start()
    try:
        for i in range(400):                                   # ~0.8 MB: the size pass must delete
            log.record(LogEvent("transition", now[0] - 3600 + i, "r", {"pad": "x" * 2000}))
        log.record(LogEvent("transition", now[0] - 2 * 86400, "two days old"))
        assert log.flush(10.0) and log.retain(10.0)
        first = EventReader(log.path).query(kind="retention")
        assert len(first) == 1 and first[0]["detail"]["by_age"] == 1 and first[0]["detail"]["by_size"] > 0, first
        assert "retention removed" in first[0]["reason"]
        for i in range(400):                                   # over the size limit again
            log.record(LogEvent("transition", now[0] + i, "r", {"pad": "x" * 2000}))
        now[0] += 600.0
        assert log.flush(10.0) and log.retain(10.0)
        rows = EventReader(log.path).query(kind="retention")
        # the first survived; the second pass (and the periodic one, due at +600 s) are on record too
        assert rows[0]["id"] == first[0]["id"] and len(rows) >= 2 and rows[-1]["detail"]["by_size"] > 0, rows
        with sqlite3.connect(log.path) as c:
            page, count, free = (c.execute(f"PRAGMA {p}").fetchone()[0]
                                 for p in ("page_size", "page_count", "freelist_count"))
        assert page * (count - free) <= 0.25 * 1024 * 1024
    finally:
        log.close()

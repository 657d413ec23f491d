"""The event log on a real SQLite file: episodes, snapshots, WAL, the bounded queue, migrations,
retention, Table II summary and export. Also the pure EpisodeTracker and the navigation window's snapshot."""
import csv
import io
import json
import os
import sqlite3
import threading

import pytest

from policies.base import Decision, predicted_collisions
from supervisor.episodes import EpisodeTracker, firing
from supervisor.events.reader import EventReader
from supervisor.events.schema import SCHEMA_VERSION, EventLogError
from supervisor.events.writer import EventWriter
from supervisor.events.records import EpisodeClose, EpisodeOpen, EpisodeUpdate, LogEvent
from supervisor.recording.window import NavigationWindow
from testbed.decision_fakes import forecast, robot, track

STOP, GO = Decision.stop("collision predicted", 1, 1.0), Decision.go()


def every(tracks, forecasts, r):
    """Every predicted collision (what the ttc policy weighs), with a 0.5 m threshold for a bare track."""
    return predicted_collisions(tracks, forecasts, r, 0.5)


def keys():
    n = iter(range(1, 10**6))
    return lambda: f"ep{next(n)}"


@pytest.fixture
def elog(tmp_path):
    log = EventWriter(tmp_path / "events.sqlite", clock=lambda: 1000.0)
    log.start()
    yield log
    log.close()


def opened(key="k1", start=10.0, horizon=1.0, tid=1, pred=0.4, actual=2.0, rv=0.2, ov=1.0, cls="person",
           snapshot=None, decision="stop"):
    return EpisodeOpen(key, start, horizon, tid, cls, cls == "person", pred, actual, rv, ov, 0.5, decision,
                       "stopped", "collision predicted", snapshot)


# ---- EpisodeTracker (pure) ----------------------------------------------------------------------------

def test_episode_tracker_opens_updates_min_and_closes():
    et = EpisodeTracker(keys())
    r = robot()
    snaps = []

    def snap():
        snaps.append(1)
        return {"odom": [], "commands": []}

    t = track(pos=(2.0, 0.0), vel=(-1.0, 0.0))                        # 1 s: 1.0 m, 3 s: 1.0 m, CPA 0 m at 2 s
    fcs = [forecast(t, r, threshold=1.2)]
    ops = et.update(1.0, [t], fcs, r, every([t], fcs, r), STOP, "stopped", snap)
    opens = [o for o in ops if isinstance(o, EpisodeOpen)]
    assert {(o.track_id, o.horizon_s) for o in opens} == {(1, 1.0), (1, 3.0)}
    three = next(o for o in opens if o.horizon_s == 3.0)
    assert three.predicted_distance_m == pytest.approx(0.0, abs=1e-9)  # the CPA counts under the next horizon up
    assert three.actual_distance_m == 2.0 and three.snapshot is not None and len(snaps) == 2
    # next frame, closer: 1 s horizon now 0.2 m (a new minimum) -> update; 3 s still 0 -> nothing
    t2 = track(pos=(1.2, 0.0), vel=(-1.0, 0.0))
    fcs = [forecast(t2, r, threshold=1.2)]
    ops = et.update(1.8, [t2], fcs, r, every([t2], fcs, r), STOP, "stopped", snap)
    assert [type(o) for o in ops if o.key == "ep1"] == [EpisodeUpdate]
    assert ops[0].predicted_distance_m == pytest.approx(0.2)
    # the prediction stops firing -> both close at that stamp
    t3 = track(pos=(5.0, 3.0), vel=(1.0, 0.0))
    fcs = [forecast(t3, r)]
    ops = et.update(2.0, [t3], fcs, r, every([t3], fcs, r), GO, "holding", snap)
    assert sorted((type(o).__name__, o.key, o.end_s) for o in ops) == [("EpisodeClose", "ep1", 2.0),
                                                                      ("EpisodeClose", "ep2", 2.0)]
    assert et.open_keys == []


def test_episode_snapshot_attached_when_the_decision_escalates_to_stop():
    et = EpisodeTracker(keys())
    r = robot()
    t = track(pos=(2.0, 0.0), vel=(-1.0, 0.0))
    fc = forecast(t, r, threshold=1.2)
    hits = every([t], [fc], r)
    ops = et.update(1.0, [t], [fc], r, hits, Decision.slow("ttc", 0.5), "slowing", lambda: {"x": 1})
    assert all(o.snapshot is None for o in ops)
    ops = et.update(1.1, [t], [fc], r, hits, STOP, "stopped", lambda: {"x": 2})
    assert len(ops) == 2 and all(isinstance(o, EpisodeUpdate) and o.decision == "stop" and o.snapshot == {"x": 2}
                                 for o in ops)
    assert et.update(1.2, [t], [fc], r, hits, STOP, "stopped", lambda: {"x": 3}) == []   # nothing new: no write


def test_firing_now_and_forecast_without_track():
    r = robot()
    near = track(pos=(0.3, 0.0))
    assert firing(every([near], [], r), []) == {1: {0.0: pytest.approx(0.3)}}
    t = track(pos=(1.0, 0.0), vel=(-1.0, 0.0))
    fired = firing(every([], [forecast(t, r)], r), [forecast(t, r)])[t.id]
    assert 1.0 in fired and 0.0 not in fired


# ---- the navigation window's snapshot --------------------------------------------------------------------

def test_the_snapshot_keeps_the_last_window_only():
    rec = NavigationWindow(snapshot_s=5.0)
    for i in range(100):
        rec.add_odom((i * 0.1, i * 0.01, 0.0, 0.0, 0.1, 0.0))
        rec.add_command(i * 0.1, (0.2, 0, 0, 0, 0, float("nan")), (0.0,) * 6)
    snap = rec.snapshot()
    assert snap["odom"][0]["stamp_s"] == pytest.approx(4.9) and snap["odom"][-1]["stamp_s"] == pytest.approx(9.9)
    assert snap["commands"][-1]["in"][5] is None
    json.dumps(snap, allow_nan=False)
    # the buffer already holds only [4.9, 9.9]; a window ending at 6.0 s gives 4.9 .. 6.0
    early = rec.snapshot(now_s=6.0)["odom"]
    assert len(early) == 12 and early[-1]["stamp_s"] == pytest.approx(6.0)


def test_one_window_serves_the_snapshot_and_the_recording_each_its_own_depth():
    win = NavigationWindow(snapshot_s=2.0, keep_s=6.0)  # the recorder wants 6 s before an episode
    for i in range(100):
        win.add_odom((i * 0.1, 0.0, 0.0, 0.0, 0.1, 0.0))
        win.add_command(i * 0.1, (0.2,) * 6, (0.1,) * 6)
    snap = win.snapshot()
    assert snap["window_s"] == 2.0 and snap["odom"][0]["stamp_s"] == pytest.approx(7.9)  # the snapshot's 2 s
    held = win.samples(0.0, 10.0)
    assert min(s.stamp_s for s in held) == pytest.approx(3.9) and {s.kind for s in held} == {"odom", "command"}
    win.hold_from(4.0)  # a pending recording from 4.0 s on: kept past the depth until it is released
    for i in range(100, 200):
        win.add_odom((i * 0.1, 0.0, 0.0, 0.0, 0.1, 0.0))
    assert min(s.stamp_s for s in win.samples(0.0, 30.0)) == pytest.approx(4.0)
    win.hold_from(None)
    win.add_odom((20.0, 0.0, 0.0, 0.0, 0.1, 0.0))
    assert min(s.stamp_s for s in win.samples(0.0, 30.0)) == pytest.approx(14.0)


def test_the_window_is_bounded_in_count_whatever_the_stamps():
    win = NavigationWindow(snapshot_s=600.0, max_samples=500)
    for i in range(5000):  # a command flood at 1 kHz: all within the window's time
        win.add_command(i * 1e-3, (0.0,) * 6, (0.0,) * 6)
    assert win.health()[0] == 500 and len(win.snapshot()["commands"]) == 500


# ---- the SQLite log -----------------------------------------------------------------------------------

def test_wal_mode_and_schema_version(elog):
    with sqlite3.connect(elog.path) as c:
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert c.execute("PRAGMA auto_vacuum").fetchone()[0] == 2   # incremental: retention gives space back
        assert c.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert [r[0] for r in c.execute("SELECT version FROM schema_version ORDER BY version")] == list(range(1, SCHEMA_VERSION + 1))


def test_episode_row_keeps_min_distance_and_snapshot(elog):
    snap = {"window_s": 5.0, "odom": [{"stamp_s": 9.5, "x": 0.0}], "commands": []}
    elog.record(opened(pred=0.4, snapshot=snap))
    elog.record(EpisodeUpdate("k1", 10.2, predicted_distance_m=0.25))
    elog.record(EpisodeUpdate("k1", 10.3, predicted_distance_m=0.3))   # not a new min: the row keeps 0.25
    assert elog.flush()
    row = EventReader(elog.path).query(kind="collision")[0]
    assert row["open"] is True and row["predicted_distance_m"] == 0.25 and "snapshot" not in row
    elog.record(EpisodeClose("k1", 11.0))
    assert elog.flush()
    full = EventReader(elog.path).get(row["id"])
    assert full["open"] is False and full["start_s"] == 10.0 and full["end_s"] == 11.0
    assert full["snapshot"] == snap and full["has_snapshot"] is True
    assert (full["track_id"], full["class_name"], full["alive"], full["horizon_s"]) == (1, "person", True, 1.0)
    assert EventReader(elog.path).get(9999) is None


def test_log_events_and_filters(elog):
    elog.record(LogEvent("transition", 5.0, "clear -> stopped", {"from": "clear", "to": "stopped"}, "stopped"))
    elog.record(opened("a", start=6.0, horizon=1.0, tid=1))
    elog.record(opened("b", start=7.0, horizon=3.0, tid=2, cls="dog"))
    elog.record(LogEvent("fault", 8.0, "perception stale", {"perception_age_s": float("nan")}))
    assert elog.flush()
    assert [r["kind"] for r in EventReader(elog.path).query()] == ["transition", "collision", "collision", "fault"]
    assert [r["track_id"] for r in EventReader(elog.path).query(kind="collision", horizon_s=3.0)] == [2]
    assert [r["class_name"] for r in EventReader(elog.path).query(class_name="dog")] == ["dog"]
    assert [r["start_s"] for r in EventReader(elog.path).query(since_s=6.5, until_s=8.0)] == [7.0, 8.0]
    first = EventReader(elog.path).query(limit=2)
    assert [r["id"] for r in EventReader(elog.path).query(after_id=first[-1]["id"])] == [3, 4]
    assert EventReader(elog.path).query(kind="fault")[0]["detail"] == {"perception_age_s": None}
    with pytest.raises(ValueError, match="limit"):
        EventReader(elog.path).query(limit=0)


def test_full_queue_drops_oldest_non_collision_first(tmp_path):
    log = EventWriter(tmp_path / "q.sqlite", queue_size=5)   # not started: the queue only fills
    log.record(LogEvent("transition", 1.0, "t1"))
    log.record(opened("a", start=2.0))
    log.record(LogEvent("transition", 3.0, "t2"))
    log.record(opened("b", start=4.0))
    log.record(LogEvent("config", 5.0, "c1"))
    assert log.health()["queue_depth"] == 5 and log.health()["dropped"] == 0
    log.record(opened("c", start=6.0))                 # full: t1 goes
    log.record(LogEvent("transition", 7.0, "t3"))      # full: t2 goes
    assert log.health()["dropped"] == 2
    log.start()
    assert log.flush()
    rows = EventReader(log.path).query()
    assert [r["reason"] if r["kind"] != "collision" else r["start_s"] for r in rows] == [2.0, 4.0, "c1", 6.0, "t3"]
    h = log.health()
    assert h == {"writable": True, "queue_depth": 0, "queue_size": 5, "dropped": 2, "written": 5, "errors": 0,
                 "rejected": 0, "last_error": None}
    log.close()


def test_queue_full_of_collisions_drops_the_incoming_non_collision(tmp_path):
    log = EventWriter(tmp_path / "q.sqlite", queue_size=2)
    log.record(opened("a", start=1.0))
    log.record(opened("b", start=2.0))
    log.record(LogEvent("transition", 3.0, "t"))
    log.record(opened("c", start=4.0))   # only collisions queued: the oldest collision goes
    log.start()
    assert log.flush()
    assert [r["start_s"] for r in EventReader(log.path).query()] == [2.0, 4.0] and log.health()["dropped"] == 2
    log.close()


def test_record_never_blocks_and_concurrent_writers_all_land(tmp_path):
    log = EventWriter(tmp_path / "c.sqlite", queue_size=100000)
    log.start()

    def burst(k):
        for i in range(500):
            log.record(LogEvent("transition", float(i), f"w{k}"))

    threads = [threading.Thread(target=burst, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert log.flush(10.0)
    assert log.health()["written"] == 2000 and len(EventReader(log.path).query(limit=10000)) == 2000
    log.close()
    log.record(LogEvent("transition", 1.0, "late"))
    assert log.health()["dropped"] == 1 and log.health()["writable"] is False


V1_DDL = """
CREATE TABLE events (id INTEGER PRIMARY KEY AUTOINCREMENT, kind TEXT NOT NULL, start_s REAL NOT NULL, end_s REAL,
  horizon_s REAL, track_id INTEGER, class_name TEXT, alive INTEGER, predicted_distance_m REAL,
  actual_distance_m REAL, robot_speed_mps REAL, object_speed_mps REAL, decision TEXT, state TEXT, snapshot TEXT,
  detail TEXT);
CREATE TABLE schema_version (version INTEGER PRIMARY KEY, applied_s REAL NOT NULL);
INSERT INTO schema_version VALUES (1, 0.0);
INSERT INTO events (kind, start_s, end_s, horizon_s, track_id, class_name, alive, predicted_distance_m,
  actual_distance_m, robot_speed_mps, object_speed_mps, decision, state, snapshot, detail)
  VALUES ('collision', 50.0, 51.0, 5.0, 9, 'person', 1, 0.3, 0.9, 0.2, 0.5, 'stop', 'stopped', '{"odom": []}', NULL);
PRAGMA user_version = 1;
"""


def test_a_newer_build_opens_an_older_file(tmp_path):
    path = tmp_path / "old.sqlite"
    with sqlite3.connect(path) as c:           # a v1 file, as the first release wrote it
        c.executescript(V1_DDL)
    log = EventWriter(path, clock=lambda: 1000.0, retention_days=1e6)
    old = EventReader(log.path).query()                          # readable even before the upgrade
    assert old[0]["track_id"] == 9 and old[0]["object_heading_rad"] is None
    log.start()
    with sqlite3.connect(path) as c:
        assert c.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert [r[0] for r in c.execute("SELECT version FROM schema_version")] == list(range(1, SCHEMA_VERSION + 1))
    log.record(opened("new", start=60.0, horizon=5.0, pred=0.1))
    assert log.flush()
    rows = EventReader(log.path).query()
    assert [r["track_id"] for r in rows] == [9, 1] and EventReader(log.path).get(rows[0]["id"])["snapshot"] == {"odom": []}
    assert EventReader(log.path).summary()[0]["count"] == 2
    log.close()


def test_a_file_from_a_newer_build_is_refused(tmp_path):
    path = tmp_path / "future.sqlite"
    with sqlite3.connect(path) as c:
        c.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    with pytest.raises(EventLogError, match="newer than this build"):
        EventWriter(path).start()


def test_readers_on_a_missing_file_say_so(tmp_path):
    with pytest.raises(EventLogError, match="no event log"):
        EventReader(tmp_path / "absent.sqlite").query()
    assert not (tmp_path / "absent.sqlite").exists()


def test_retention_by_age(tmp_path):
    now = [100 * 86400.0]
    log = EventWriter(tmp_path / "r.sqlite", retention_days=30.0, clock=lambda: now[0])
    log.start()
    log.record(LogEvent("transition", now[0] - 40 * 86400, "old"))
    log.record(LogEvent("transition", now[0] - 10 * 86400, "recent"))
    log.record(opened("open-old", start=now[0] - 50 * 86400))   # still open: kept
    assert log.flush() and len(EventReader(log.path).query()) == 3
    assert log.retain()
    assert sorted(r["reason"] for r in EventReader(log.path).query(kind="transition")) == ["recent"]
    assert [r["reason"] for r in EventReader(log.path).query(kind="collision")] == ["collision predicted"]
    log.close()


def test_retention_by_size_removes_oldest_first(tmp_path):
    log = EventWriter(tmp_path / "s.sqlite", max_size_mb=0.25, clock=lambda: 1000.0)
    log.start()
    blob = "x" * 2000
    for i in range(400):                        # ~0.8 MB of rows
        log.record(LogEvent("transition", float(i), "r", {"pad": blob}))
    assert log.flush()
    assert log.retain()
    rows = EventReader(log.path).query(kind="transition", limit=10000)
    assert 0 < len(rows) < 400
    assert rows[-1]["start_s"] == 399.0 and rows[0]["start_s"] > 0.0   # the newest survive
    with sqlite3.connect(log.path) as c:
        page, count, free = (c.execute(f"PRAGMA {p}").fetchone()[0] for p in ("page_size", "page_count",
                                                                             "freelist_count"))
    assert page * (count - free) <= 0.25 * 1024 * 1024
    assert os.path.getsize(log.path) <= 0.3 * 1024 * 1024      # the space went back to the file system
    log.close()


def _table_ii_rows(elog):
    # horizon 1: three episodes; horizon 3: one; plus a non-collision row that must not count
    data = [("a", 1.0, 0.2, 0.3, 0.1, 0.9), ("b", 1.0, 0.4, 0.5, 0.2, 1.2), ("c", 1.0, 0.03, 0.9, 0.3, 0.3),
            ("d", 3.0, 0.35, 0.7, 0.17, 0.46)]
    for i, (k, h, pred, act, rv, ov) in enumerate(data):
        elog.record(opened(k, start=10.0 + i, horizon=h, pred=pred, actual=act, rv=rv, ov=ov,
                           cls="person" if k != "b" else "dog"))
    elog.record(LogEvent("transition", 20.0, "x"))
    assert elog.flush()


def test_summary_reproduces_table_ii_by_hand(elog):
    _table_ii_rows(elog)
    s = EventReader(elog.path).summary()
    assert [r["horizon_s"] for r in s] == [1.0, 3.0] and [r["count"] for r in s] == [3, 1]
    one = s[0]
    assert one["predicted_distance_m"]["mean"] == pytest.approx((0.2 + 0.4 + 0.03) / 3)
    assert (one["predicted_distance_m"]["min"], one["predicted_distance_m"]["max"]) == (0.03, 0.4)
    assert one["actual_distance_m"]["mean"] == pytest.approx((0.3 + 0.5 + 0.9) / 3)
    assert one["robot_speed_mps"] == {"mean": pytest.approx(0.2), "min": 0.1, "max": 0.3}
    assert one["object_speed_mps"] == {"mean": pytest.approx(0.8), "min": 0.3, "max": 1.2}
    assert s[1]["predicted_distance_m"] == {"mean": 0.35, "min": 0.35, "max": 0.35}
    dogs = EventReader(elog.path).summary(class_name="dog")
    assert [(r["horizon_s"], r["count"]) for r in dogs] == [(1.0, 1)]
    assert EventReader(elog.path).summary(since_s=12.5) == [dict(s[1])]


def test_export_csv_and_json(elog):
    _table_ii_rows(elog)
    text = "".join(EventReader(elog.path).export("csv", kind="collision"))
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [r["start_s"] for r in rows] == ["10.0", "11.0", "12.0", "13.0"] and rows[0]["class_name"] == "person"
    data = json.loads("".join(EventReader(elog.path).export("json", horizon_s=1.0)))
    assert [d["predicted_distance_m"] for d in data] == [0.2, 0.4, 0.03]
    assert json.loads("".join(EventReader(elog.path).export("json", class_name="nobody"))) == []
    chunks = list(EventReader(elog.path).export("json", limit=3))
    assert len(json.loads("".join(chunks))) == 3
    with pytest.raises(ValueError, match="csv"):
        EventReader(elog.path).export("xml")


# ---- the CLI ------------------------------------------------------------------------------------------

def test_cli_summary_list_export(elog, capsys, tmp_path):
    from deepspatial.cli import main

    _table_ii_rows(elog)
    assert main(["events", "summary", "--db", elog.path]) == 0
    out = capsys.readouterr().out
    assert "4 predicted-collision episode(s)" in out and "0.210" in out   # mean predicted distance at 1 s
    assert main(["events", "summary", "--db", elog.path, "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["count"] == 3
    assert main(["events", "list", "--db", elog.path, "--kind", "collision", "--horizon", "3"]) == 0
    out = capsys.readouterr().out
    assert "track 1 (person) at 3 s" in out and out.count("\n") == 2 and out.split()[:2] == ["id", "start"]
    dest = tmp_path / "out.csv"
    assert main(["events", "export", "--format", "csv", "--db", elog.path, "--class", "dog", "-o", str(dest)]) == 0
    assert [r["class_name"] for r in csv.DictReader(dest.open())] == ["dog"]
    assert main(["events", "export", "--db", elog.path, "--kind", "transition"]) == 0
    assert [r["reason"] for r in json.loads(capsys.readouterr().out)] == ["x"]
    assert main(["events", "show", "1", "--db", elog.path, "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["id"] == 1
    assert main(["events", "show", "1", "--db", elog.path]) == 0
    assert capsys.readouterr().out.startswith("event 1: ")
    assert main(["events", "list", "--db", str(tmp_path / "none.sqlite")]) == 2
    assert "no such file" in capsys.readouterr().err

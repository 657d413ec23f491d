"""Fleet review at scale: 50 robots shipping at once into one PostgreSQL that already holds 1 M events, and
what a reviewer waits for meanwhile and after: one robot's shift (8 h) of events, and the fleet's Table II.

    python -m benchmarks.fleet_load [--events 1000000] [--robots 50] [--ship-rows 1000] [--no-compare]

A throw-away cluster from Debian's binaries in a temp dir (durable settings: fsync and synchronous_commit on),
the fleet schema applied by the shipper's own migrations, then 1 M events over 30 days bulk-loaded with COPY
(50 robots, a fifth of them collision episodes at 1 / 3 / 5 s horizons). Each robot is then a process of its
own with a fresh local SQLite log of ``--ship-rows`` events (every 50th an episode with a 20 kB recording, to
a file:// store), and all start shipping at one signal: rows per second = all rows / the wall time until
the last is done. Latencies go through ``fleet.reader.FleetReader`` (what ``fleet serve`` answers with) as
the read-only role, during the ship and after it, then again without the review indexes (``--no-compare``
skips that) to show what they buy.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


DAY = 86400.0
INDEXES = ("events_robot_start", "events_start", "events_collision_summary")


def bulk_load(pg, n_events: int, robots: list[str], t_end: float) -> float:
    """COPY ``n_events`` rows spread over the robots and the 30 days before ``t_end``; returns seconds."""
    import psycopg

    from fleet import schema

    t0 = time.perf_counter()
    per = n_events // len(robots)
    rng = np.random.default_rng(1)
    with psycopg.connect(pg.ship_url, autocommit=True) as conn:
        schema.migrate(conn)
        with conn.cursor() as cur:
            for name in robots:
                cur.execute("INSERT INTO fleet.robots (name, first_seen_s, last_seen_s, shipped_through) "
                            "VALUES (%s, %s, %s, %s)", (name, t_end - 30 * DAY, t_end, per))
            cols = ("robot", "local_id", "kind", "start_s", "end_s", "horizon_s", "track_id", "class_name",
                    "predicted_distance_m", "actual_distance_m", "robot_speed_mps", "object_speed_mps", "decision",
                    "state", "reason", "recording_status", "shipped_s")
            with cur.copy(f"COPY fleet.events ({', '.join(cols)}) FROM STDIN") as copy:
                for name in robots:
                    starts = np.sort(rng.uniform(t_end - 30 * DAY, t_end, per))
                    coll = rng.random(per) < 0.2
                    hz = rng.choice([1.0, 3.0, 5.0], per)
                    pd, ad = rng.uniform(0.0, 0.6, per), rng.uniform(0.3, 2.0, per)
                    rs, os_ = rng.uniform(0.0, 0.8, per), rng.uniform(0.0, 1.5, per)
                    for i in range(per):
                        t = float(starts[i])
                        if coll[i]:
                            copy.write_row((name, i + 1, "collision", t, t + 1.0, float(hz[i]), i, "person",
                                            float(pd[i]), float(ad[i]), float(rs[i]), float(os_[i]), "stop",
                                            "stopped", "predicted collision", "none", t))
                        else:
                            copy.write_row((name, i + 1, "transition", t, t, None, None, None, None, None, None,
                                            None, None, "clear", "clear", "none", t))
        conn.execute("VACUUM ANALYZE fleet.events")  # the visibility map: index-only scans for Table II
    return time.perf_counter() - t0


def _robot_log(directory: Path, n: int, t_end: float, first_id: int) -> Path:
    """The robot's log goes on where its preloaded history stops: local ids from ``first_id``."""
    import sqlite3

    from supervisor.events.records import EpisodeClose, EpisodeOpen, LogEvent
    from supervisor.events.writer import EventWriter

    path = directory / "events.sqlite"
    w = EventWriter(path, queue_size=max(10, 2 * n))
    w.start()
    with sqlite3.connect(path) as conn:  # AUTOINCREMENT keeps the sequence past a deleted row
        conn.execute("INSERT INTO events (id, kind, start_s) VALUES (?, 'transition', 0)", (first_id - 1,))
        conn.execute("DELETE FROM events WHERE id = ?", (first_id - 1,))
    for i in range(n):
        t = t_end + i * 0.1
        if i % 50 == 49:
            rec = directory / f"episode-{i}.mcap"
            rec.write_bytes(os.urandom(20_000))
            w.record(EpisodeOpen(f"k{i}", t, 1.0, i, "person", True, 0.3, 0.5, 0.4, 0.8, 0.0, "stop", "stopped",
                                 "bench", {"odom": []}, str(rec)))
            w.record(EpisodeClose(f"k{i}", t + 0.05))
        else:
            w.record(LogEvent("transition", t, reason=f"row {i}", state="clear"))
    w.flush(60.0)
    w.close()
    return path


def _ship_one(db: str, log: str, store_url: str, robot: str, go, done) -> None:
    from fleet.shipper import Shipper

    shipper = Shipper(db, log, store_url, robot, batch_rows=200, connect_timeout_s=60.0).open()  # 50 at once on 2 cores
    go.wait()
    t0 = time.perf_counter()
    res = shipper.run(follow=False)
    done.put((robot, res.shipped, t0, time.perf_counter()))
    shipper.close()


def _pcts(xs: list[float]) -> dict:
    a = np.asarray(xs) * 1000.0
    return {"n": len(xs), "p50_ms": round(float(np.percentile(a, 50)), 2),
            "p99_ms": round(float(np.percentile(a, 99)), 2), "max_ms": round(float(a.max()), 2)}


def measure_reads(reader, robots: list[str], t_end: float, n_list: int, n_summary: int) -> dict:
    """A shift's event list (random robot, random 8 h shift of the 30 days) and the fleet's Table II."""
    rng = random.Random(3)
    lists, tables = [], []
    for _ in range(n_list):
        start = t_end - rng.randrange(90) * 8 * 3600.0
        t0 = time.perf_counter()
        rows = reader.query(robot=rng.choice(robots), since_s=start - 8 * 3600.0, until_s=start, limit=100)
        lists.append(time.perf_counter() - t0)
        assert rows is not None
    for _ in range(n_summary):
        t0 = time.perf_counter()
        reader.summary()
        tables.append(time.perf_counter() - t0)
    return {"shift_list": _pcts(lists), "fleet_table_ii": _pcts(tables)}


def _plans(pg, robot: str, t_end: float) -> dict:
    import psycopg

    with psycopg.connect(pg.review_url, autocommit=True) as conn:
        def plan(sql, args):
            return [r[0] for r in conn.execute("EXPLAIN " + sql, args).fetchall()]
        return {
            "shift_list": plan("SELECT * FROM fleet.events WHERE robot = %s AND start_s >= %s AND start_s <= %s "
                               "ORDER BY id LIMIT 100", (robot, t_end - 8 * 3600.0, t_end)),
            "fleet_table_ii": plan("SELECT horizon_s, count(*), avg(predicted_distance_m) FROM fleet.events "
                                   "WHERE kind = 'collision' AND horizon_s IS NOT NULL GROUP BY horizon_s", ()),
        }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=int, default=1_000_000)
    ap.add_argument("--robots", type=int, default=50)
    ap.add_argument("--ship-rows", type=int, default=1000, help="new events each robot ships at once")
    ap.add_argument("--no-compare", action="store_true", help="skip the run without the review indexes")
    args = ap.parse_args(argv)
    from fleet.app import open_reader
    from testbed.pg_harness import PgCluster

    robots = [f"robot-{i:02d}" for i in range(args.robots)]
    t_end = time.time() - 3600.0
    pg = PgCluster({"fsync": "on", "synchronous_commit": "on", "full_page_writes": "on",
                    "shared_buffers": "256MB"}).init()
    work = Path(tempfile.mkdtemp(prefix="deepspatial-fleet-bench-"))
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start",
           "events_preloaded": args.events,
           "robots": args.robots}
    try:
        out["copy_s"] = round(bulk_load(pg, args.events, robots, t_end), 1)
        print(f"bulk-loaded {args.events} events with COPY in {out['copy_s']} s", file=sys.stderr, flush=True)
        logs = []
        for name in robots:
            d = work / name
            d.mkdir()
            logs.append(str(_robot_log(d, args.ship_rows, time.time(), args.events // len(robots) + 1)))
        ctx = mp.get_context("spawn")
        go, done = ctx.Event(), ctx.Queue()
        procs = [ctx.Process(target=_ship_one, args=(pg.ship_url, log, f"file://{work}/store", name, go, done))
                 for name, log in zip(robots, logs)]
        for p in procs:
            p.start()
        time.sleep(1.0)  # a moment for the shippers to open; the ingest is timed from each one's go
        reader = open_reader(pg.review_url, f"file://{work}/store")
        go.set()
        during = measure_reads(reader, robots, t_end, 100, 10)
        results = [done.get(timeout=600) for _ in procs]
        wall = max(r[3] for r in results) - min(r[2] for r in results)
        for p in procs:
            p.join(30)
        shipped = sum(r[1] for r in results)
        assert shipped == args.robots * args.ship_rows, f"shipped {shipped} of {args.robots * args.ship_rows} rows"
        out["ingest"] = {"rows": shipped, "wall_s": round(wall, 2), "rows_per_s": round(shipped / wall),
                         "batch_rows": 200, "recordings_per_robot": args.ship_rows // 50}
        out["reads_while_shipping"] = during
        out["reads_after"] = measure_reads(reader, robots, t_end, 300, 30)
        out["plans"] = _plans(pg, robots[0], t_end)
        if not args.no_compare:
            pg.admin_sql(*(f"DROP INDEX fleet.{i}" for i in INDEXES), "VACUUM ANALYZE fleet.events", db="fleet")
            out["reads_without_review_indexes"] = measure_reads(reader, robots, t_end, 30, 10)
        reader.pool.close()
    finally:
        pg.close()
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()

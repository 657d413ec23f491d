"""Fleet review with real parts: PostgreSQL from Debian's binaries in a temp dir, moto's S3 server on
127.0.0.1, the real event writer and the `deepspatial events ship` CLI as a subprocess, `fleet serve`'s app
over real HTTP. The shipper is SIGKILLed mid-ship and the database stopped mid-ship: nothing lost, nothing twice."""
import hashlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

psycopg = pytest.importorskip("psycopg")
pytest.importorskip("obstore")

from testbed.pg_harness import PgCluster, S3Server  # noqa: E402
from supervisor.events.reader import EventReader  # noqa: E402
from supervisor.events.records import EpisodeClose, EpisodeOpen, LogEvent  # noqa: E402
from supervisor.events.writer import EventWriter  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "deepspatial.cli"]
SHIP_CHILD = [sys.executable, str(ROOT / "tests" / "support" / "procs" / "fleet_ship.py")]
TOKEN = "fleet-test-token"


@pytest.fixture(scope="module")
def pg():
    cluster = PgCluster().init()
    yield cluster
    cluster.close()


@pytest.fixture(scope="module")
def s3():
    server = S3Server()
    old = {k: os.environ.get(k) for k in server.env}
    os.environ.update(server.env)  # obstore (in this process and the CLI's) reads AWS_* from the environment
    yield server
    for k, v in old.items():
        os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    server.close()


def _env():
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _ship(log, pg, s3, robot, *extra, timeout=120):
    return subprocess.run(CLI + ["events", "ship", "--db", str(log), "--to", pg.ship_url, "--recordings", s3.url,
                                 "--robot", robot, *extra], cwd=ROOT, env=_env(), capture_output=True, text=True,
                          timeout=timeout)


def _admin(pg):
    return psycopg.connect(pg.url("admin", "admin-secret"), autocommit=True, connect_timeout=2)


def _central(pg, robot):
    with _admin(pg) as conn:
        return conn.execute("SELECT local_id, kind, start_s, reason, recording, recording_status FROM fleet.events "
                            "WHERE robot = %s ORDER BY local_id", (robot,)).fetchall()


def _shipped(conn, robot) -> int:
    """The robot's rows in the central table (0 before the first shipper has made the schema)."""
    try:
        return conn.execute("SELECT count(*) FROM fleet.events WHERE robot = %s", (robot,)).fetchone()[0]
    except psycopg.errors.UndefinedTable:
        return 0


def _count(pg, robot):
    """``_shipped`` over a connection of its own (the database may have been restarted since the last call)."""
    with _admin(pg) as conn:
        return _shipped(conn, robot)


def _assert_same(pg, robot, log):
    local = EventReader(log).query(limit=10000)
    central = _central(pg, robot)
    ids = [r[0] for r in central]
    assert len(ids) == len(set(ids)), "a row landed twice"
    assert ids == [r["id"] for r in local]
    assert [(r[1], r[2], r[3]) for r in central] == [(r["kind"], r["start_s"], r["reason"]) for r in local]
    return local, central


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    """A real supervisor's log of the head-on scenario (sim API: rendered tokens, real pipeline, recorder)."""
    from sim.world import scenarios
    from sim.runner import RunConfig, run
    from sim.stack import StackSupervisor
    from supervisor.config import Config

    path = tmp_path_factory.mktemp("robot") / "events.sqlite"
    sup = StackSupervisor(Config(), path)
    try:
        run(scenarios.get("head_on"), sup, RunConfig(seed=3, mount=sup.mount(), duration_s=12.0))
    finally:
        sup.close()
    return path


@pytest.fixture(scope="module")
def big_log(tmp_path_factory):
    """2,000 rows: 1,950 transitions and 50 closed episodes, each with its own 20 kB recording."""
    d = tmp_path_factory.mktemp("big")
    w = EventWriter(d / "events.sqlite", queue_size=10000)
    w.start()
    rng = random.Random(7)
    t0 = time.time() - 3600.0
    for i in range(2000):
        t = t0 + i * 0.5
        if i % 40 == 39:
            rec = d / f"episode-{i}.mcap"
            rec.write_bytes(rng.randbytes(20_000))
            w.record(EpisodeOpen(f"k{i}", t, 1.0, i, "person", True, 0.3, 0.5, 0.4, 0.8, 0.0, "stop", "stopped",
                                 f"episode {i}", {"odom": [{"stamp_s": t, "x": 0.0, "y": 0.0}]}, str(rec)))
            w.record(EpisodeClose(f"k{i}", t + 0.2))
        else:
            w.record(LogEvent("transition", t, reason=f"row {i}", state="clear"))
    assert w.flush(30.0)
    w.close()
    return d / "events.sqlite"


def _serve(pg, s3, tmp_path):
    from api.server import ApiServer
    from fleet.app import create_fleet_app, open_reader

    reader = open_reader(pg.review_url, s3.url, cache_dir=str(tmp_path / "cache"))
    return reader, ApiServer(create_fleet_app(reader, TOKEN), "127.0.0.1", 0).start()


def test_a_log_shipped_twice_lands_once_and_the_fleet_serves_it_with_table_ii_and_the_recording(pg, s3, sim_log,
                                                                                                 tmp_path):
    first = _ship(sim_log, pg, s3, "robot-1")
    assert first.returncode == 0, first.stderr
    second = _ship(sim_log, pg, s3, "robot-1")
    assert second.returncode == 0, second.stderr
    assert "shipped 0 event(s)" in second.stdout, second.stdout
    local, _ = _assert_same(pg, "robot-1", sim_log)
    mine = EventReader(sim_log)
    episodes = [r for r in local if r["kind"] == "collision"]
    assert episodes and any(r["recording"] for r in episodes)
    reader, server = _serve(pg, s3, tmp_path)
    auth = {"Authorization": f"Bearer {TOKEN}"}
    try:
        with httpx.Client(base_url=server.url, headers=auth, timeout=30.0) as http:
            assert httpx.get(server.url + "/api/v1/events", timeout=10).status_code == 401  # the same token auth
            items, cursor = [], None
            while True:
                page = http.get("/api/v1/events", params={"robot": "robot-1", "limit": 50,
                                                          **({"cursor": cursor} if cursor else {})}).json()
                items += page["items"]
                cursor = page["next_cursor"]
                if cursor is None:
                    break
            assert len(items) == len(local) and [i["local_id"] for i in items] == [r["id"] for r in local]
            table = http.get("/api/v1/events/summary", params={"robot": "robot-1"}).json()["rows"]
            assert table and [(r["horizon_s"], r["count"]) for r in table] == \
                [(r["horizon_s"], r["count"]) for r in mine.summary()]
            assert http.get("/api/v1/events", params={"robot": "../x"}).status_code == 422
            recorded = next(i for i in items if i["kind"] == "collision" and i["recording_status"] == "stored")
            path = next(r["recording"] for r in local if r["id"] == recorded["local_id"])
            got = http.get(f"/api/v1/events/{recorded['id']}/recording")
            assert got.status_code == 200 and got.content == Path(path).read_bytes()  # byte-identical
            page = http.get(f"/api/v1/events/{recorded['id']}").json()
            assert page["robot"] == "robot-1" and page["snapshot"] is not None
            png = http.get(f"/api/v1/events/{recorded['id']}/plot.png")
            assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
            assert http.get(f"/api/v1/events/{recorded['id']}/frames").json()["available"] is True
            csv = http.get("/api/v1/events/export", params={"robot": "robot-1"}).text
            assert csv.count("\r\n") == len(local) + 1
            robots = {r["robot"]: r for r in http.get("/api/v1/robots", params={"since_s": 0}).json()["items"]}
            r1 = robots["robot-1"]
            assert r1["backlog"] == 0 and r1["last_seen_age_s"] < 120
            assert sum(s["episodes"] for s in r1["episodes_per_shift"]) == sum(r["count"] for r in table)
    finally:
        server.stop()
        reader.pool.close()


def test_the_review_service_refuses_the_shippers_role_and_starts_on_the_read_only_one(pg, s3, sim_log):
    _ship(sim_log, pg, s3, "robot-1")
    env = {**_env(), "DEEPSPATIAL_API_TOKEN": TOKEN}
    bad = subprocess.run(CLI + ["fleet", "serve", "--db", pg.ship_url, "--recordings", s3.url, "--port", "0"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "can write" in bad.stderr and "ship-secret" not in bad.stderr
    with psycopg.connect(pg.review_url, autocommit=True) as conn:
        with pytest.raises(psycopg.errors.InsufficientPrivilege):
            conn.execute("DELETE FROM fleet.events")


def test_ship_to_an_unreachable_or_wrong_url_is_one_line_and_exit_2_within_15_s(pg, s3, sim_log):
    dead = f"postgresql://ds_ship:pw@127.0.0.1:{_free_port()}/fleet"
    for to, robot, expect in ((dead, "robot-1", "unreachable"), ("mysql://x@h/db", "robot-1", "postgresql://"),
                              (pg.ship_url, "../etc", "not a safe identifier")):
        t0 = time.monotonic()
        out = subprocess.run(CLI + ["events", "ship", "--db", str(sim_log), "--to", to, "--recordings", s3.url,
                                    "--robot", robot], cwd=ROOT, env=_env(), capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 2 and time.monotonic() - t0 < 15.0, out
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and expect in lines[0] and "pw@" not in lines[0], out.stderr
    bad_store = subprocess.run(CLI + ["events", "ship", "--db", str(sim_log), "--to", pg.ship_url, "--recordings",
                                      "ftp://x/y", "--robot", "robot-1"], cwd=ROOT, env=_env(),
                               capture_output=True, text=True, timeout=60)
    assert bad_store.returncode == 2 and "ftp://x/y" in bad_store.stderr


def _free_port():
    from testbed.pg_harness import free_port

    return free_port()


def test_a_recording_over_the_quota_is_skipped_with_a_row_that_says_so(pg, s3, big_log, tmp_path):
    cfg = tmp_path / "fleet.yaml"
    cfg.write_text("fleet:\n  max_recording_mb: 0.01\n")
    out = _ship(big_log, pg, s3, "robot-quota", "--config", str(cfg), "--batch", "1000")
    assert out.returncode == 0, out.stderr
    rows = [r for r in _central(pg, "robot-quota") if r[1] == "collision"]
    assert len(rows) == 50 and all(r[4] is None and r[5].startswith("skipped: ") and "quota" in r[5] for r in rows)


def test_the_shipper_killed_20_times_mid_ship_and_restarted_lands_every_row_once(pg, s3, big_log):
    rng = random.Random(11)
    kills, seen = 0, 0
    # the kill point is counted in rows, not seconds: CI's faster machine shipped the whole log in 18 timed
    # kills; 1 to 4 batches past the last kill, then up to 10 ms more, lands inside some later batch
    with _admin(pg) as conn:   # one connection, polled every 2 ms
        while kills < 20:
            proc = subprocess.Popen(SHIP_CHILD + [pg.ship_url, str(big_log), s3.url, "robot-kill", "7"], cwd=ROOT,
                                    env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            target = seen + rng.randint(1, 28)
            deadline = time.monotonic() + 60.0
            while proc.poll() is None and _shipped(conn, "robot-kill") < target and time.monotonic() < deadline:
                time.sleep(0.002)
            time.sleep(rng.uniform(0.0, 0.01))
            if proc.poll() is not None:
                break  # it finished the whole ship before the kill
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            kills += 1
            seen = _shipped(conn, "robot-kill")
    assert kills == 20, f"the ship finished after {kills} kills: make the batches smaller"
    assert 0 < seen < 2000
    final = _ship(big_log, pg, s3, "robot-kill")
    assert final.returncode == 0, final.stderr
    local, central = _assert_same(pg, "robot-kill", big_log)
    _assert_recordings(s3, local, central)


def _assert_recordings(s3, local, central):
    import obstore
    from fleet.store import open_store

    store = open_store(s3.url)
    by_id = {r["id"]: r for r in local}
    stored = [c for c in central if c[5] == "stored"]
    assert len(stored) == 50
    for c in stored:
        want = Path(by_id[c[0]]["recording"]).read_bytes()
        assert hashlib.sha256(bytes(obstore.get(store, c[4]).bytes())).digest() == hashlib.sha256(want).digest()


def test_the_database_stopped_mid_ship_and_restarted_loses_and_duplicates_nothing(pg, s3, big_log):
    proc = subprocess.Popen(SHIP_CHILD + [pg.ship_url, str(big_log), s3.url, "robot-dbdown", "5"], cwd=ROOT,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60.0
        while proc.poll() is None and _count(pg, "robot-dbdown") == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, "the ship finished before the database could be stopped"
        pg.stop("immediate")  # as a crash: no clean shutdown
        time.sleep(1.0)  # the shipper is down with it for a while; it must be retrying, not exiting
        assert proc.poll() is None
        pg.start()
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "retrying" in err  # the warning, with backoff
    local, central = _assert_same(pg, "robot-dbdown", big_log)
    _assert_recordings(s3, local, central)


def test_the_shipper_process_of_run_ships_what_the_robot_logs_while_it_runs(pg, s3, tmp_path):
    from fleet.process import ShipperProcess
    from supervisor.config import validate

    log = tmp_path / "events.sqlite"
    w = EventWriter(log)
    w.start()
    cfg = validate({"events": {"path": str(log)}, "fleet": {"enabled": True, "db": pg.ship_url, "robot": "robot-run",
                                                              "recordings": s3.url, "poll_s": 0.2}})
    shipper = ShipperProcess(cfg).start()
    try:
        for i in range(30):
            w.record(LogEvent("transition", time.time(), reason=f"live {i}", state="clear"))
        assert w.flush(10.0)
        deadline = time.monotonic() + 60.0
        while _count(pg, "robot-run") < 30 and time.monotonic() < deadline:
            assert shipper.alive
            time.sleep(0.05)
        assert _count(pg, "robot-run") == 30
    finally:
        shipper.stop()
        w.close()


def test_fleet_settings_are_checked_by_the_one_config_model():
    from supervisor.config import ConfigError, validate

    with pytest.raises(ConfigError, match="fleet"):
        validate({"fleet": {"enabled": True, "robot": "r1"}})
    with pytest.raises(ConfigError, match="fleet.robot"):
        validate({"fleet": {"robot": "a/b"}})

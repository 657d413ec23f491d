"""Durability of the event log (issue 7), with real processes, real signals and real SQLite files.

- SIGKILL at random moments while a child logs ~20k rows/s: after every kill the file opens, passes
  ``PRAGMA integrity_check`` and holds every row the log acknowledged (``EventWriter(on_commit=...)``).
- SIGTERM / SIGINT on a process running SupervisorService: ``close()`` flushes every accepted row, closes
  the episodes and checkpoints the WAL.
- Disk full / read-only (a tiny tmpfs, mounted when this process may): gating goes on, ``health()`` says
  writable False with the error, ``/api/v1/ready`` reports the log unhealthy; space back -> writable again.
"""
from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing, contextmanager
from pathlib import Path

import httpx
import pytest

from testbed.api_live import serve, wait_for
from supervisor.events.writer import EventWriter, EventLogError
from supervisor.events.records import LogEvent

from tests.support.procs.gating_check import SimClock, clear_service, feed, gating_still_works

ROOT = Path(__file__).resolve().parents[2]
PROCS = ROOT / "tests" / "support" / "procs"


# ---- the acknowledgement itself ----------------------------------------------------------------------------------

def test_on_commit_acknowledges_exactly_the_committed_rows(tmp_path):
    acked: list[int] = []
    log = EventWriter(tmp_path / "e.sqlite", on_commit=acked.extend)
    log.start()
    seqs = [log.record(LogEvent("command", 1.0 + i, f"row {i}")) for i in range(600)]
    assert seqs == list(range(1, 601))
    assert log.flush(10.0)
    assert acked == seqs  # in order, each once, only after its batch committed
    log.close()
    assert log.record(LogEvent("command", 9.0, "after close")) is None


def test_rows_evicted_by_a_full_queue_are_never_acknowledged(tmp_path):
    acked: list[int] = []
    log = EventWriter(tmp_path / "e.sqlite", queue_size=10, on_commit=acked.extend)
    seqs = [log.record(LogEvent("command", float(i), f"row {i}")) for i in range(50)]  # writer not started yet
    log.start()
    assert log.flush(10.0)
    assert acked == seqs[-10:] and log.health()["dropped"] == 40
    log.close()


def test_a_failing_on_commit_callback_does_not_stop_the_writer(tmp_path):
    def boom(_seqs):
        raise RuntimeError("observer bug")

    log = EventWriter(tmp_path / "e.sqlite", on_commit=boom)
    log.start()
    for i in range(3):
        log.record(LogEvent("command", float(i), f"row {i}"))
        assert log.flush(5.0)
    assert log.health()["written"] == 3 and log.health()["writable"]
    log.close()


# ---- SIGKILL in a loop ---------------------------------------------------------------------------------------------

def _acked_rows(ack_file: Path) -> set[int]:
    rows: set[int] = set()
    if not ack_file.exists():
        return rows
    text = ack_file.read_text()
    for line in text.split("\n")[:-1]:  # the last piece has no newline yet when the kill cut it: not an ack
        tag, first, last = line.split()
        assert tag == "A"
        rows.update(range(int(first), int(last) + 1))
    return rows


def _check_file(db: Path) -> None:
    with closing(sqlite3.connect(f"file:{db}?mode=rw", uri=True)) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert conn.execute("PRAGMA user_version").fetchone()[0] >= 1


def _stored_rows(db: Path, run: int) -> set[int]:
    with closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True)) as conn:
        return {int(r[0].split(":")[1]) for r in conn.execute("SELECT reason FROM events WHERE reason LIKE ?",
                                                              (f"{run}:%",))}


def _kill_loop(tmp_path: Path, kills: int, seed: int) -> dict:
    """Start the writer, SIGKILL it at a random moment, verify the file; ``kills`` times on one file."""
    rng = random.Random(seed)
    db = tmp_path / "events.sqlite"
    acked_total = stored_total = early = 0
    for run in range(kills):
        ack = tmp_path / f"ack{run}"
        proc = subprocess.Popen([sys.executable, str(PROCS / "event_writer.py"), str(db), str(run), str(ack)],
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            if rng.random() < 0.25:  # sometimes during start-up (imports, open, migration, retention)
                early += 1
                time.sleep(rng.uniform(0.0, 0.4))
            else:  # mostly while logging: after the first acknowledgement, a random moment later
                wait_for(lambda: proc.poll() is not None or bool(_acked_rows(ack)), timeout_s=30.0,
                         what="the writer's first acknowledgement")
                assert proc.poll() is None, proc.stderr.read().decode()
                time.sleep(rng.uniform(0.0, 0.5))
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
        assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
        proc.stderr.close()
        acked = _acked_rows(ack)
        if not db.exists():
            assert not acked
            continue
        _check_file(db)
        stored = _stored_rows(db, run)
        missing = acked - stored
        assert not missing, f"run {run}: {len(missing)} acknowledged rows lost, e.g. {sorted(missing)[:5]}"
        acked_total += len(acked)
        stored_total += len(stored)
    log = EventWriter(db)  # and the next start is clean
    log.start()
    log.close()
    _check_file(db)
    return {"kills": kills, "early_kills": early, "acked_rows": acked_total, "stored_rows": stored_total}


def test_sigkill_while_logging_loses_no_acknowledged_row(tmp_path):
    figures = _kill_loop(tmp_path, kills=15, seed=7)
    print(f"durability: {figures}")
    assert figures["acked_rows"] > 1000  # the kills did land while rows were flowing


@pytest.mark.soak
@pytest.mark.timeout(1800)
def test_sigkill_soak(tmp_path):
    figures = _kill_loop(tmp_path, kills=200, seed=11)
    print(f"durability soak: {figures}")
    assert figures["acked_rows"] > 10000


# ---- SIGTERM / SIGINT: the service flushes and closes ---------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_flushes_and_closes_the_service_log(tmp_path, sig):
    db = tmp_path / "svc.sqlite"
    proc = subprocess.Popen([sys.executable, str(PROCS / "service_proc.py"), str(db)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        # under load for a random moment: frames, commands (some non-finite), config changes, episodes
        time.sleep(random.Random(int(sig)).uniform(0.8, 1.5))
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["dropped"] == 0 and report["rows"] > 20, report
    wal = Path(f"{db}-wal")
    assert not wal.exists() or wal.stat().st_size == 0, "WAL not checkpointed at close"
    _check_file(db)
    with closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True)) as conn:
        rows, still_open = conn.execute("SELECT count(*), coalesce(sum(open), 0) FROM events").fetchone()
        kinds = {k for (k,) in conn.execute("SELECT DISTINCT kind FROM events")}
    assert rows == report["rows"], report
    assert still_open == 0  # close() ended the open collision episodes
    assert {"collision", "command", "config", "transition"} <= kinds


# ---- disk full and read-only ---------------------------------------------------------------------------------------

@contextmanager
def tiny_tmpfs(path: Path, size_kb: int):
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root / CAP_SYS_ADMIN): {r.stderr.strip()}")
    try:
        yield lambda opts: subprocess.run(["mount", "-o", f"remount,{opts}", str(path)], check=True)
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _fill_disk(directory: Path) -> Path:
    """Take every free byte of the file system with a ballast file (ENOSPC for everything after)."""
    ballast = directory / "ballast"
    fd = os.open(ballast, os.O_WRONLY | os.O_CREAT)
    try:
        while os.write(fd, b"\0" * 4096):
            pass
    except OSError:
        pass
    finally:
        os.close(fd)
    return ballast


def _fill(svc, clock: SimClock, rows: int) -> None:
    for i in range(rows):
        svc.events.record(LogEvent("command", clock.t, f"filler {i}", {"pad": "x" * 2000}))


@pytest.mark.timeout(60)
def test_disk_full_gating_continues_and_the_api_reports_the_log_unhealthy(tmp_path):
    clock = SimClock()
    with tiny_tmpfs(tmp_path / "fs", 1024):
        svc = clear_service(tmp_path / "fs" / "events.sqlite", clock)
        try:
            feed(svc, clock, 5)
            assert svc.events.flush(5.0) and svc.events.health()["writable"]
            ballast = _fill_disk(tmp_path / "fs")
            _fill(svc, clock, 100)  # ~200 kB of rows onto a full disk
            svc.events.flush(10.0)
            wait_for(lambda: not svc.events.health()["writable"], what="the log to notice the full disk")
            health = svc.events.health()
            assert "full" in health["last_error"], health
            gating_still_works(svc, clock)
            with serve(svc) as c:
                r = c.get("/api/v1/ready")
                assert r.status_code == 503
                body = r.json()
                assert body["checks"]["log_writable"] is False and "log_writable" in body["reasons"]
                assert "full" in c.get("/api/v1/status").json()["events"]["last_error"]
            ballast.unlink()  # space back: the next batch commits and the log is healthy again
            svc.events.record(LogEvent("command", clock.t, "after the disk was freed"))
            assert svc.events.flush(10.0)
            assert svc.events.health()["writable"] and svc.events.health()["last_error"] is None
            assert svc.history.query(kind="command", limit=10000)[-1]["reason"] == "after the disk was freed"
        finally:
            svc.close()


def test_read_only_file_at_start_is_a_start_error(tmp_path):
    clock = SimClock()
    with tiny_tmpfs(tmp_path / "fs", 4096) as remount:
        db = tmp_path / "fs" / "events.sqlite"
        log = EventWriter(db, clock=clock)
        log.start()
        log.close()
        remount("ro")
        try:
            with pytest.raises(EventLogError, match=str(db)):
                clear_service(db, clock)
        finally:
            remount("rw")


def test_file_size_limit_gating_continues_and_the_api_reports_it(tmp_path):
    """The same without root: RLIMIT_FSIZE in a child process makes its log file unable to grow."""
    db = tmp_path / "events.sqlite"
    proc = subprocess.Popen([sys.executable, str(PROCS / "full_disk_service.py"), str(db)], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line, proc.stderr.read() if proc.poll() is not None else "no report"
        report = json.loads(line)
        assert report["gating"] == "ok", report
        assert report["health"]["writable"] is False and report["health"]["last_error"], report
        r = httpx.get(f"http://127.0.0.1:{report['port']}/api/v1/ready", timeout=5)
        assert r.status_code == 503 and r.json()["checks"]["log_writable"] is False, r.text
    finally:
        proc.stdin.close()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
    _check_file(db)


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permission bits (the tmpfs variant covers root)")
def test_read_only_file_at_start_is_a_start_error_without_root(tmp_path):
    db = tmp_path / "ro" / "events.sqlite"
    log = EventWriter(db)
    log.start()
    log.close()
    db.chmod(0o444)
    db.parent.chmod(0o555)
    try:
        with pytest.raises(EventLogError, match=str(db)):
            clear_service(db, SimClock())
    finally:
        db.parent.chmod(0o755)

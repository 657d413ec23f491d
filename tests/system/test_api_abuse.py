"""The API against hostile clients, over real HTTP (uvicorn on a free port, raw sockets and httpx): the stream
cap under a burst, 503 + Retry-After when the media workers are busy, frames served from an index made once
per recording, an export that stops reading when its client leaves, the open-files limit raised, idle and
half-open connections closed or shed so /health still answers (issue 28, point 3)."""
from __future__ import annotations

import json
import resource
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from testbed.api_live import real_service, record_episodes, seed_events, serve, wait_for
from supervisor.events.reader import EventReader
from supervisor.recording.reading import read_recording

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def service(tmp_path):
    with real_service(tmp_path) as svc:
        yield svc


def test_forty_simultaneous_streams_get_at_most_the_cap(service):
    """All 40 requests are in before any stream ends; the cap (16) is counted where a slot is granted."""
    n = 40
    with serve(service, stream_hz=5.0) as c:
        cap = c.server.app.state.streams.limit
        go, codes, lock = threading.Barrier(n), [], threading.Lock()
        all_answered = threading.Event()

        def client():
            with httpx.Client(base_url=str(c.base_url), timeout=30.0) as h:
                go.wait(30)
                with h.stream("GET", "/api/v1/stream") as r:
                    with lock:
                        codes.append((r.status_code, r.headers.get("retry-after")))
                        if len(codes) == n:
                            all_answered.set()
                    all_answered.wait(60)  # hold the stream open until every request has its answer

        threads = [threading.Thread(target=client, daemon=True) for _ in range(n)]
        for t in threads:
            t.start()
        assert all_answered.wait(60), f"only {len(codes)} of {n} answered"
        for t in threads:
            t.join(30)
        ok = [code for code, _ in codes if code == 200]
        busy = [retry for code, retry in codes if code == 503]
        assert 1 <= len(ok) <= cap and len(ok) + len(busy) == n, codes
        assert all(retry == "1" for retry in busy), codes
        wait_for(lambda: c.server.app.state.streams.open == 0, 10.0, what="every stream's slot given back")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A log with recorded episodes (real recorder, real MCAP files): its folder."""
    tmp = tmp_path_factory.mktemp("recorded")
    record_episodes(tmp)
    return tmp


def _episode(service) -> dict:
    rows = [e for e in service.history.query(kind="collision", limit=100) if e["recording"]]
    assert rows, "no recorded episode"
    return rows[0]


def test_frames_come_from_an_index_made_once_per_recording(recorded, monkeypatch):
    from api import event_media

    with real_service(recorded) as service, serve(service) as c:
        row = _episode(service)
        media = c.server.app.state.media
        listing = c.get(f"/api/v1/events/{row['id']}/frames", timeout=60.0).json()  # the one read
        assert listing["available"] and len(listing["items"]) >= 20, listing
        truth = read_recording(row["recording"], frames=True).frames
        for i in (0, 7, len(truth) - 1, 0):
            r = c.get(f"/api/v1/events/{row['id']}/frames/{i}")
            assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
            assert r.content == truth[i][1]
        assert media.reads == 1 and media.frame_reads == 0  # one read for the listing and four frames (in memory)
        assert c.get(f"/api/v1/events/{row['id']}/frames/{len(truth)}").status_code == 404
        plot = c.get(f"/api/v1/events/{row['id']}/plot.png", timeout=60.0)  # a drawing: seconds on a busy machine
        assert plot.status_code == 200 and plot.content[:8] == b"\x89PNG\r\n\x1a\n"
        assert c.get(f"/api/v1/events/{row['id']}/plot.png").content == plot.content
        assert media.reads == 1 and media.plots == 1  # the picture from the same read, drawn once
        monkeypatch.setattr(event_media, "FRAME_BYTES_PER_RECORDING", 1024)  # too big to keep: seek instead
        path = Path(row["recording"])
        path.write_bytes(path.read_bytes())  # the same file rewritten: a new version, read again
        path.touch()
        for i in (3, 3, 9):
            assert c.get(f"/api/v1/events/{row['id']}/frames/{i}").content == truth[i][1]
        assert media.reads == 2 and media.frame_reads == 3  # each frame one seek, the file read once


def test_busy_media_workers_answer_503_with_retry_after(recorded):
    with real_service(recorded) as service, serve(service) as c:
        row = _episode(service)
        workers = c.server.app.state.media.workers
        held = 0
        while workers.acquire(blocking=False):  # every worker taken, as by slow plots in flight
            held += 1
        try:
            r = c.get(f"/api/v1/events/{row['id']}/plot.png")
            assert r.status_code == 503 and r.headers["retry-after"] == "1", (r.status_code, r.text)
            assert "busy" in r.json()["detail"]
            assert c.get("/api/v1/health").status_code == 200  # the rest of the API goes on
        finally:
            for _ in range(held):
                workers.release()
        assert held >= 1
        assert c.get(f"/api/v1/events/{row['id']}/plot.png", timeout=60.0).status_code == 200  # drawn: slow when busy


class CountingReader(EventReader):
    """The real event reader, counting the pages it reads."""

    pages = 0

    def query(self, **kw):
        CountingReader.pages += 1
        return super().query(**kw)


def _raw_request(port: int, path: str, rcvbuf: int = 4096) -> socket.socket:
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)  # a client that reads nothing, with little room
    s.connect(("127.0.0.1", port))
    s.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
    return s


def test_an_export_reads_no_further_than_its_client_and_stops_when_it_leaves(service):
    n, rows_per_page = 400, 10
    blob = [{"stamp_s": float(i), "x": 0.123456789 * i, "y": -1.0, "note": "x" * 40} for i in range(600)]
    seed_events(service, [dict(start_s=100.0 + i, horizon_s=1.0, track_id=1, class_name="person",
                               predicted_distance_m=0.2, actual_distance_m=2.0, robot_speed_mps=0.5,
                               object_speed_mps=1.0) for i in range(n)])
    # seed_events writes small snapshots; give every row a ~50 kB one, as a real episode's
    import sqlite3

    with sqlite3.connect(service.events.path) as db:
        db.execute("UPDATE events SET snapshot = ?", (json.dumps({"odom": blob}),))
    service.history = CountingReader(service.events.path)
    with serve(service) as c:
        exports = c.server.app.state.exports
        sock = _raw_request(c.server.port, "/api/v1/events/export?format=json")
        try:
            assert sock.recv(64).startswith(b"HTTP/1.1 200")
            seen = []

            def stalled():  # no new page for a second: the export waits for the client
                seen.append(CountingReader.pages)
                return len(seen) > 5 and seen[-1] == seen[-6]

            wait_for(stalled, 30.0, interval_s=0.2, what="the export to wait for its client")
            assert 0 < CountingReader.pages < n / rows_per_page / 2, CountingReader.pages  # not read ahead
            assert exports.open == 1
        finally:
            sock.close()
        wait_for(lambda: exports.open == 0, 10.0, what="the export's slot given back after the client left")
        left_at = CountingReader.pages
        assert c.get("/api/v1/health").status_code == 200
        assert CountingReader.pages <= left_at + 1 < n / rows_per_page  # at most the page in flight


def _closed_by_server(sock: socket.socket) -> bool:
    sock.setblocking(False)  # a socket with a timeout would wait for it before the non-blocking read
    try:
        return sock.recv(1) == b""
    except BlockingIOError:
        return False
    except OSError:  # reset
        return True


def test_idle_and_slow_header_connections_are_closed_and_oversized_headers_refused(service):
    with serve(service, server_options={"header_timeout_s": 0.5}) as c:
        port = c.server.port
        silent = socket.create_connection(("127.0.0.1", port))
        slow = socket.create_connection(("127.0.0.1", port))
        t0 = time.monotonic()
        slow.sendall(b"GET /api/v1/health HTTP/1.1\r\n")

        def both_closed() -> bool:  # a header line every 0.1 s on one, nothing on the other
            try:
                slow.sendall(b"X-Slow: 1\r\n")
            except OSError:
                pass
            return _closed_by_server(silent) and _closed_by_server(slow)

        try:
            wait_for(both_closed, 10.0, interval_s=0.1, what="the server to close both connections")
        finally:
            silent.close()
            slow.close()
        assert time.monotonic() - t0 >= 0.45  # at the headers' deadline, not before
        big = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        try:
            big.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 100_000)
            assert big.recv(64).startswith(b"HTTP/1.1 431")
        finally:
            big.close()
        assert c.get("/api/v1/health").status_code == 200


def _api_parent(tmp_path, soft: int, hard: int):
    """tests/support/procs/api_parent.py (a real service, its API in a process of its own) started under an
    open-files limit of ``soft``/``hard``, as systemd starts a service; returns (process, port, api pid)."""
    def limit():
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))

    parent = subprocess.Popen([sys.executable, str(ROOT / "tests" / "support" / "procs" / "api_parent.py"),
                               str(tmp_path / "events.sqlite")], stdout=subprocess.PIPE, text=True, preexec_fn=limit)
    info = json.loads(parent.stdout.readline())
    return parent, info["port"], info["api_pid"]


def _nofile(pid: int) -> tuple[int, int]:
    line = next(x for x in Path(f"/proc/{pid}/limits").read_text().splitlines() if x.startswith("Max open files"))
    soft, hard = line.split()[3:5]
    return int(soft), int(hard)


def test_the_api_process_raises_its_open_files_limit_to_the_hard_one(tmp_path):
    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard <= 256:
        pytest.skip(f"hard open-files limit {hard}: nothing to raise to")
    parent, port, api_pid = _api_parent(tmp_path, 256, hard)
    try:
        assert _nofile(parent.pid)[0] == 256  # the service as started
        want = hard if hard != resource.RLIM_INFINITY else 1 << 20
        assert _nofile(api_pid) == (want, want if hard != resource.RLIM_INFINITY else _nofile(api_pid)[1])
        assert httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=5.0).status_code == 200
    finally:
        parent.kill()
        parent.wait(10.0)


def test_half_open_connections_past_the_cap_are_shed_and_health_still_answers(tmp_path):
    """A hard limit of 300 (nothing to raise to): the cap is 140 connections, and 400 half-open ones (half
    silent, half with a partial request) shed the oldest instead of locking /health out."""
    parent, port, _ = _api_parent(tmp_path, 300, 300)
    idle = []
    try:
        for i in range(400):
            s = socket.create_connection(("127.0.0.1", port))
            if i % 2:
                s.sendall(b"GET /api/v1/status HTTP/1.1\r\nHost: x\r\n")
            idle.append(s)
        t0 = time.monotonic()
        r = httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=10.0)
        assert r.status_code == 200 and time.monotonic() - t0 < 5.0  # 2 s on a quiet machine (the benchmark)
        closed = wait_for(lambda: (lambda c: c if sum(c) >= 400 - 140 - 1 else None)(
            [_closed_by_server(s) for s in idle]), 10.0, what="the oldest idle connections shed")
        assert not any(closed[-100:]), closed.index(False)  # the oldest went, the newest stay (until their deadline)
    finally:
        for s in idle:
            s.close()
        parent.kill()
        parent.wait(10.0)

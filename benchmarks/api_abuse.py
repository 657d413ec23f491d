"""The API against hostile clients (issue 28, point 3), with the gate timed beside it.

    python -m benchmarks.api_abuse [--phase-s 8] [--events 10000] [--connections 1500]

The real supervisor service over a real SQLite log, its API in a process of its own (``api.isolation:
process``, as ``deepspatial run`` serves it) on 127.0.0.1 and a free port, both started under a soft limit
of 1024 open files (systemd's default; the API raises its own to the hard limit). The log holds episodes
recorded by the real recorder (MCAP files) and ``--events`` copies of them (their real snapshots), so
plots, frames and exports have real work to do. Perception frames from the real pipeline arrive at 15 Hz.

Each phase runs its clients in a process of their own for ``--phase-s`` seconds while that process probes
/health over a new connection every 0.1 s and this one times the gate (SupervisorService.on_command at
20 Hz, as benchmarks/api_load.py does) and samples the API process's RSS (VmRSS from /proc):

- idle: no clients (the baseline);
- page: the event page's requests (frames list, picture, every frame; 6 connections, as a browser), cold
  and then warm: the time until the page is filled;
- half-open: ``--connections`` connections, half silent, half stopped inside a request's headers;
- streams: 40 simultaneous GET /stream (at most the cap, 16, may get one);
- plots: 48 clients asking for the pictures and frames of random episodes, as fast as answered;
- exports: four clients that ask for the JSON export of the whole log and never read it.

Prints one line per phase (/health p50/p99/max and failures, the API's peak RSS, the gate's median and p99
beside the idle median, what the clients got) and a JSON object with every figure. Nothing listens
beyond 127.0.0.1; every count and duration is bounded.
"""
from __future__ import annotations

import argparse
import http.client
import json
import multiprocessing as mp
import os
import platform
import random
import resource
import socket
import sqlite3
import statistics
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from benchmarks.http_client import nearest_rank

SOFT_NOFILE = 1024
HEALTH_TIMEOUT_S = 5.0


# --- the clients' process ---------------------------------------------------------------------------------

def _get(port: int, path: str, timeout_s: float = 30.0) -> tuple[int, bytes, dict]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout_s)
    try:
        conn.request("GET", path)
        r = conn.getresponse()
        return r.status, r.read(), dict(r.getheaders())
    finally:
        conn.close()


def _probe_health(port: int, stop: threading.Event, out: list) -> None:
    """GET /health over a new connection every 0.1 s: its latency (a failure counts as the timeout)."""
    while not stop.is_set():
        t0 = time.perf_counter()
        try:
            ok = _get(port, "/api/v1/health", HEALTH_TIMEOUT_S)[0] == 200
        except OSError:
            ok = False
        out.append((time.perf_counter() - t0, ok))
        stop.wait(0.1)


def _page(port: int, event_id: int) -> dict:
    """The event page's requests, six at a time: the seconds until all are answered, and their codes."""
    t0 = time.perf_counter()
    status, body, _ = _get(port, f"/api/v1/events/{event_id}/frames")
    items = json.loads(body)["items"] if status == 200 else []
    paths = [f"/api/v1/events/{event_id}/plot.png"] + [f"/api/v1/events/{event_id}/frames/{f['index']}" for f in items]
    def code(path: str) -> str:
        try:
            return str(_get(port, path)[0])
        except OSError as err:
            return type(err).__name__

    with ThreadPoolExecutor(6) as pool:
        codes = list(pool.map(code, paths))
    return {"fill_s": round(time.perf_counter() - t0, 3), "frames": len(items),
            "codes": {str(c): codes.count(c) for c in set(codes)}}


def _half_open(port: int, n: int, hold_s: float) -> dict:
    socks, refused = [], 0
    for i in range(n):
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=5.0)
            if i % 2:
                s.sendall(b"GET /api/v1/status HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # never the blank line
            socks.append(s)
        except OSError:
            refused += 1
    time.sleep(hold_s)
    shed = 0
    for s in socks:
        s.setblocking(False)
        try:
            shed += s.recv(1) == b""
        except BlockingIOError:
            pass
        except OSError:
            shed += 1
        s.close()
    return {"opened": len(socks), "refused": refused, "closed_by_server": shed}


def _streams(port: int, n: int, hold_s: float) -> dict:
    go, codes, lock = threading.Barrier(n), [], threading.Lock()

    def one() -> None:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30.0)
        go.wait(30)
        try:
            conn.request("GET", "/api/v1/stream")
            r = conn.getresponse()
            with lock:
                codes.append(r.status)
            time.sleep(hold_s)  # hold the stream open: the others arrive while it is
        except OSError as err:
            with lock:
                codes.append(type(err).__name__)
        finally:
            conn.close()

    with ThreadPoolExecutor(n) as pool:
        list(pool.map(lambda _: one(), range(n)))
    return {"requests": n, "codes": {str(c): codes.count(c) for c in set(codes)}}


def _plots(port: int, n: int, ids: list[int], frames: int, duration_s: float) -> dict:
    end = time.monotonic() + duration_s
    codes: dict[str, int] = {}
    lock = threading.Lock()
    rng = random.Random(5)

    def client(k: int) -> None:
        while time.monotonic() < end:
            eid = rng.choice(ids)
            path = f"/api/v1/events/{eid}/plot.png" if k % 4 else f"/api/v1/events/{eid}/frames/{rng.randrange(frames)}"
            try:
                code = str(_get(port, path)[0])
            except OSError as err:
                code = type(err).__name__
            with lock:
                codes[code] = codes.get(code, 0) + 1

    with ThreadPoolExecutor(n) as pool:
        list(pool.map(client, range(n)))
    return {"clients": n, "codes": codes}


def _exports(port: int, n: int, hold_s: float) -> dict:
    socks, heads = [], []
    for _ in range(n):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect(("127.0.0.1", port))
        s.sendall(b"GET /api/v1/events/export?format=json HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        heads.append(s.recv(12).decode(errors="replace"))  # the status line's start, then nothing more is read
        socks.append(s)
    time.sleep(hold_s)
    for s in socks:
        s.close()
    return {"clients": n, "status": heads}


def clients_main(kind: str, port: int, args: dict, out) -> None:
    """One phase's clients, with /health probed beside them (a process of its own)."""
    stop, health = threading.Event(), []
    prober = threading.Thread(target=_probe_health, args=(port, stop, health), daemon=True)
    prober.start()
    t = args["phase_s"]
    if kind == "idle":
        time.sleep(t)
        result = {}
    elif kind == "page":
        result = {"cold": _page(port, args["event_id"]), "warm": _page(port, args["event_id"])}
        time.sleep(max(0.0, t - 2.0))
    elif kind == "half-open":
        result = _half_open(port, args["connections"], t)
    elif kind == "streams":
        result = _streams(port, 40, t)
    elif kind == "plots":
        result = _plots(port, 48, args["ids"], args["frames"], t)
    else:
        result = _exports(port, 4, t)
    stop.set()
    prober.join(HEALTH_TIMEOUT_S + 1)
    lat = [s for s, _ in health]
    out.put({**result, "health": {"n": len(lat), "failed": sum(1 for _, ok in health if not ok),
                                  "p50_ms": nearest_rank(lat, 50) * 1e3, "p99_ms": nearest_rank(lat, 99) * 1e3,
                                  "max_ms": max(lat) * 1e3 if lat else None}})


# --- the orchestrator ---------------------------------------------------------------------------------------

def _seed(db: Path, n: int) -> tuple[list[int], int, int]:
    """Copy the recorded episodes ``n`` times in all (their snapshots and recordings): (ids, frames, bytes)."""
    cols = [r[1] for r in sqlite3.connect(db).execute("PRAGMA table_info(events)") if r[1] not in ("id", "episode")]
    with sqlite3.connect(db) as conn:
        src = [r[0] for r in conn.execute("SELECT id FROM events WHERE kind = 'collision' AND recording IS NOT NULL")]
        per = max(1, n // len(src))
        for sid in src:
            conn.execute(f"WITH RECURSIVE k(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM k WHERE i < ?) "
                         f"INSERT INTO events ({', '.join(cols)}) SELECT {', '.join(cols)} FROM events, k "
                         f"WHERE events.id = ?", (per, sid))
        ids = [r[0] for r in conn.execute("SELECT id FROM events WHERE kind = 'collision'")]
        size = conn.execute("SELECT avg(length(snapshot)) FROM events WHERE kind = 'collision'").fetchone()[0]
    return ids, len(src), int(size or 0)


def _rss_kb(pid: int) -> int:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:  # the API process is gone (its restart is logged)
        return 0
    return next((int(x.split()[1]) for x in text.splitlines() if x.startswith("VmRSS:")), 0)


def _nofile(pid: int) -> str:
    line = next(x for x in Path(f"/proc/{pid}/limits").read_text().splitlines() if x.startswith("Max open files"))
    return "/".join(line.split()[3:5])


def run_phase(kind: str, service, server, args: dict, ctx) -> dict:
    """One phase: its clients in a child process, the gate timed here, the API's RSS sampled."""
    from benchmarks.api_load import _summary, gate_phase

    q = ctx.Queue()
    proc = ctx.Process(target=clients_main, args=(kind, server.port, args, q))
    proc.start()
    rss, stop = [], threading.Event()

    def sample() -> None:
        while not stop.wait(0.25):
            rss.append(_rss_kb(server.pid))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    time.sleep(0.5)  # the child imports and connects
    gate = _summary(gate_phase(service, 20.0, args["phase_s"]))
    try:
        result = q.get(timeout=args["phase_s"] + 300)
    finally:
        proc.join(30)
        if proc.is_alive():
            proc.kill()
    stop.set()
    sampler.join(2)
    return {"phase": kind, **result, "gate": gate, "api_rss_peak_mb": round(max(rss, default=0) / 1024, 1),
            "api_restarts": server.restarts}


def _line(r: dict, idle_median_us: float) -> str:
    h, g = r["health"], r["gate"]
    extra = {k: v for k, v in r.items() if k not in ("phase", "health", "gate", "api_rss_peak_mb")}
    h = {**h, "max_ms": h["max_ms"] or float("nan")}
    return (f"{r['phase']:>9}: /health p50 {h['p50_ms']:.1f} ms p99 {h['p99_ms']:.1f} ms max {h['max_ms']:.1f} ms "
            f"({h['failed']}/{h['n']} failed) | API RSS peak {r['api_rss_peak_mb']:.0f} MB | gate median "
            f"{g['median_us']:.1f} us ({g['median_us'] - idle_median_us:+.1f} vs idle) p99 {g['p99_us']:.1f} us"
            f" | {json.dumps(extra)}")


PHASES = ("page", "half-open", "streams", "plots", "exports")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase-s", type=float, default=8.0, help="seconds per phase")
    ap.add_argument("--events", type=int, default=10000, help="events in the log (copies of recorded episodes)")
    ap.add_argument("--connections", type=int, default=1500, help="half-open connections")
    ap.add_argument("--phases", default=",".join(PHASES),
                    help=f"comma-separated phases to run after idle (default all: {','.join(PHASES)})")
    args = ap.parse_args(argv)
    phases = ["idle"] + [p for p in args.phases.split(",") if p and p != "idle"]
    unknown = sorted(set(phases) - {"idle", *PHASES})
    if unknown:
        ap.error(f"unknown phase(s) {unknown}; the phases are {', '.join(PHASES)}")
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")  # an API restart is shown

    from testbed.api_live import record_episodes
    from api.server import start_api
    from benchmarks.api_load import Feeder
    from supervisor.config import Config, merge
    from supervisor.build import build_service
    from supervisor.events.writer import EventWriter

    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    with tempfile.TemporaryDirectory() as tmp:
        db = record_episodes(Path(tmp), collide_at=(8.0, 20.0), seconds=28.0, frame_hz=2.0)  # the default rate
        ids, recorded, snap_bytes = _seed(db, args.events)
        cfg = merge(Config(), {"events": {"path": str(db)}})
        resource.setrlimit(resource.RLIMIT_NOFILE, (SOFT_NOFILE, hard))  # as systemd starts a service
        service = build_service(cfg, events=EventWriter(str(db)))
        service.start()
        server = start_api(service, cfg.api.model_copy(update={"port": 0, "isolation": "process"}), environ={})
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))  # the clients' process needs 1,500 sockets
        feeder = Feeder(service, 10)
        feeder.thread.start()
        ctx = mp.get_context("spawn")
        frames = json.loads(_get(server.port, f"/api/v1/events/{ids[0]}/frames")[1])["items"]
        phase_args = {"phase_s": args.phase_s, "event_id": ids[-1], "ids": ids, "frames": len(frames),
                      "connections": args.connections}
        results = []
        try:
            from benchmarks.api_load import gate_phase

            gate_phase(service, 20.0, 1.0)  # warm up
            for kind in phases:
                results.append(run_phase(kind, service, server, phase_args, ctx))
            nofile = _nofile(server.pid)
        finally:
            feeder.stop.set()
            feeder.thread.join(5)
            server.stop()
            service.close()
    idle = results[0]["gate"]["median_us"]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    print(f"log: {len(ids)} episodes ({recorded} recorded, the rest copies; snapshots {snap_bytes / 1024:.0f} kB); "
          f"service started under a soft limit of {SOFT_NOFILE} open files, the API process's limit then {nofile}")
    for r in results:
        print(_line(r, idle))
    worst = max(r["gate"]["median_us"] for r in results[1:])
    print(f"gate median: idle {idle:.1f} us, worst phase {worst:.1f} us "
          f"({(worst - idle) / 1000:+.3f} ms; target +0.2 ms)")
    print(json.dumps({"results": results, "nofile": nofile, "events": len(ids), "snapshot_bytes": snap_bytes}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Does the REST API slow the control path? The gate's latency (SupervisorService.on_command, timed
around each call from a 20 Hz thread) while idle, then while a separate process sends 200 requests/s to
GET /api/v1/status for the same duration. Target: p99 under load within 2x of the idle p99.

    python -m benchmarks.api_load [--duration 10] [--rate 200] [--cmd-hz 20] [--objects 10] [--isolation process]

The service is the real one over a real SQLite event log in a temporary directory, served as
``deepspatial run`` serves it (api.server.start_api): by default from a process of its own fed snapshots
(api.process.ApiProcess), or with ``--isolation thread`` by uvicorn in a thread of this process. Perception frames from the real pipeline
(``--objects`` walking people) arrive at 15 Hz in both phases so /status has something to say. The load
generator runs in its own process, like a real client, paced open-loop (no waiting for slow replies).
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import sys
import tempfile
import threading
import time

import numpy as np

from api.server import start_api
from benchmarks.http_client import open_loop_gets
from perception.types import Box, OdomSample, RobotState, Token
from supervisor.build import build_service
from supervisor.config import Config
from supervisor.events.writer import EventWriter
from supervisor.gate import Command
from supervisor.perception_factory import build_pipeline
from supervisor.core import SupervisorService


def _percentile(xs, q):
    return float(np.percentile(np.asarray(xs), q)) if xs else math.nan


def _load(base_url: str, rate_hz: float, duration_s: float, threads: int, out: "mp.Queue") -> None:
    """Child process: ``rate_hz`` GETs of /status per second for ``duration_s``, over ``threads`` clients."""
    out.put(open_loop_gets(base_url, ("/api/v1/status",), rate_hz, duration_s, threads))


class Feeder:
    """Odometry + perception frames at ``frame_hz`` (a robot parked at the origin, people walking past)."""

    def __init__(self, service: SupervisorService, objects: int, frame_hz: float = 15.0) -> None:
        self.service, self.objects, self.period_s = service, objects, 1.0 / frame_hz
        self.pipeline = build_pipeline(service.config())
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.t0 = time.time()

    def run(self) -> None:
        rng = np.random.default_rng(3)
        y0 = rng.uniform(2.0, 6.0, self.objects)
        x0 = rng.uniform(-4.0, 4.0, self.objects)
        v = rng.uniform(0.5, 1.2, self.objects) * rng.choice([-1, 1], self.objects)
        while not self.stop.is_set():
            now = time.time()
            t = now - self.t0
            self.service.on_odom(OdomSample(now, 0.0, 0.0, 0.0, 0.0, 0.0))
            robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0, now)
            xs = (x0 + v * t + 4.0) % 8.0 - 4.0  # walk across the view, wrap around
            tokens = [Token("person", 0.9, Box(320.0, 240.0, 60.0, 160.0), now, position=(float(y0[i]), float(xs[i]), 0.9),
                            hist_peak=100 + i % 50, valid_points=300) for i in range(self.objects)]
            frame = self.pipeline.step(tokens, now, robot)
            self.service.on_frame(frame.tracks, frame.forecasts, robot, now, frame.timings_ms)
            self.stop.wait(self.period_s)


def gate_phase(service: SupervisorService, cmd_hz: float, duration_s: float) -> list[float]:
    """Call on_command at ``cmd_hz`` for ``duration_s``; return each call's wall time (s)."""
    period, n = 1.0 / cmd_hz, int(duration_s * cmd_hz)
    out = []
    start = time.perf_counter()
    cmd = Command(0.4, 0.0, 0.0, 0.0, 0.0, 0.2)
    for i in range(n):
        wait = start + i * period - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        t0 = time.perf_counter()
        service.on_command(cmd, time.time())
        out.append(time.perf_counter() - t0)
    return out


def _summary(xs: list[float]) -> dict:
    us = [x * 1e6 for x in xs]
    return {"n": len(us), "median_us": _percentile(us, 50), "p99_us": _percentile(us, 99), "max_us": max(us)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per phase")
    ap.add_argument("--rate", type=float, default=200.0, help="API requests per second under load")
    ap.add_argument("--cmd-hz", type=float, default=20.0)
    ap.add_argument("--objects", type=int, default=10)
    ap.add_argument("--threads", type=int, default=4, help="client threads in the load process")
    ap.add_argument("--isolation", choices=("process", "thread"), default="process", help="where the API runs")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        cfg = Config()
        service = build_service(cfg, events=EventWriter(os.path.join(tmp, "events.sqlite")))
        service.start()
        api = cfg.api.model_copy(update={"enabled": True, "port": 0, "isolation": args.isolation})
        server = start_api(service, api, environ={})
        feeder = Feeder(service, args.objects)
        feeder.thread.start()
        try:
            gate_phase(service, args.cmd_hz, 1.0)  # warm up: state clear, caches hot
            idle = gate_phase(service, args.cmd_hz, args.duration)
            ctx = mp.get_context("spawn")
            q = ctx.Queue()
            loader = ctx.Process(target=_load, args=(server.url, args.rate, args.duration,
                                                     args.threads, q))
            loader.start()
            time.sleep(0.5)  # the child imports httpx and paces from its own start
            loaded = gate_phase(service, args.cmd_hz, args.duration)
            load = q.get(timeout=args.duration + 30)
            loader.join(10)
            state = service.status().state
        finally:
            feeder.stop.set()
            feeder.thread.join(5)
            server.stop()
            service.close()

    i, l = _summary(idle), _summary(loaded)
    ratio = l["p99_us"] / i["p99_us"] if i["p99_us"] > 0 else math.inf
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"perception: {args.objects} walking people at 15 Hz; gate: on_command at {args.cmd_hz:g} Hz; state {state}; "
          f"API isolation: {args.isolation}")
    print(f"API load: {load['requests']} GET /api/v1/status in {load['elapsed_s']:.1f} s "
          f"= {load['requests'] / load['elapsed_s']:.0f} req/s, codes {load['codes']}, "
          f"HTTP p50 {load['p50_ms']:.2f} ms p99 {load['p99_ms']:.2f} ms, late sends {load['late']}")
    print(f"gate idle : n={i['n']} median {i['median_us']:.1f} us  p99 {i['p99_us']:.1f} us  max {i['max_us']:.1f} us")
    print(f"gate load : n={l['n']} median {l['median_us']:.1f} us  p99 {l['p99_us']:.1f} us  max {l['max_us']:.1f} us")
    verdict = "PASS" if ratio <= 2.0 else "FAIL"
    print(f"p99 load/idle = {ratio:.2f}x (target <= 2x): {verdict}")
    print(json.dumps({"idle": i, "load": l, "api": load, "p99_ratio": ratio, "verdict": verdict}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

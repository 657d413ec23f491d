"""In-process cost of the decision layer: SupervisorService.on_command (state check + gate) and on_frame
(policy + state machine + episode tracking + event queueing), for 1, 10 and 100 tracks.

    python -m benchmarks.decision_cost [--frames 2000] [--objects 1,10,100] [--policy paper]

Tracks and forecasts are built before the clock starts (constant-velocity fakes as in the tests). The event
log is a real SQLite file in a temporary directory; its writer thread runs alongside. Prints median and
p99 in microseconds. Cross-process ROS latency is measured elsewhere (the node benchmark).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time

import numpy as np

from perception.types import OdomSample
from supervisor.build import build_service
from supervisor.config import Config, merge
from supervisor.gate import Command
from testbed.decision_fakes import forecast, robot, track


def frames(n: int, count: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-6, 6, (n, 2))
    vel = rng.uniform(-1.2, 1.2, (n, 2))
    out = []
    for k in range(count):
        t = 1000.0 + 0.1 * k
        p = pos + vel * (0.1 * (k % 50))
        r = robot(v=0.4, stamp=t)
        tr = [track(i + 1, pos=tuple(p[i]), vel=tuple(vel[i]), stamp=t) for i in range(n)]
        out.append((t, tr, [forecast(x, r) for x in tr], r))
    return out


def stats_us(samples):
    a = np.asarray(samples) * 1e6
    return f"median {np.median(a):8.1f} us   p99 {np.percentile(a, 99):8.1f} us"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--objects", default="1,10,100")
    ap.add_argument("--policy", default="paper")
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, python "
          f"{platform.python_version()}; policy {args.policy}")
    for n in [int(x) for x in args.objects.split(",")]:
        data = frames(n, args.frames)
        now = [data[0][0]]
        with tempfile.TemporaryDirectory() as d:
            cfg = merge(Config(), {"events": {"path": os.path.join(d, "ev.sqlite")}, "policy": {"kind": args.policy}})
            svc = build_service(cfg, clock=lambda: now[0])
            svc.start()
            t_frame, t_cmd = [], []
            cmd = Command(0.4, 0, 0, 0, 0, 0.1)
            for t, tr, fc, r in data:
                now[0] = t
                svc.on_odom(OdomSample(t, 0.0, 0.0, 0.0, 0.4, 0.0))
                t0 = time.perf_counter()
                svc.on_frame(tr, fc, r, t)
                t1 = time.perf_counter()
                svc.on_command(cmd, t)
                t2 = time.perf_counter()
                t_frame.append(t1 - t0)
                t_cmd.append(t2 - t1)
            svc.close()
        print(f"{n:4d} tracks  on_frame   {stats_us(t_frame)}")
        print(f"{n:4d} tracks  on_command {stats_us(t_cmd)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

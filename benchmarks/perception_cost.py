"""SPEC 9.2: per-frame wall time of tokens -> tracks -> predictions + collision checks -> decision.

    python -m benchmarks.perception_cost [--frames 1000] [--objects 1,10,100] [--tracker kalman]

Objects walk realistically (0.5-1.5 m/s, heading random walk, bouncing in a square whose size grows with
their number so density stays that of a busy corridor), seen at 10 Hz with 3 cm noise and 5 % missed
detections; the robot drives at 0.5 m/s turning at 0.2 rad/s. The detector and lexical stages are
excluded (tokens are built before the clock starts). The start-up heap is frozen first, as the perception node
does (``supervisor.process_tuning``: full GC passes then skip the imports' objects). Prints median and p99 per
stage, in ms.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numpy as np

from perception.types import Box, RobotState, Token
from policies.registry import make_policy
from supervisor.config import load
from supervisor.perception_factory import build_pipeline
from supervisor.process_tuning import freeze_startup_heap

BOX = Box(320.0, 240.0, 60.0, 160.0)
RATE_HZ = 10.0


def scenario(n: int, frames: int, seed: int = 1):
    """Per frame: (stamp, tokens, robot). Tokens are built here, outside the timed region."""
    rng = np.random.default_rng(seed)
    side = max(6.0, 3.0 * math.sqrt(n))
    pos = rng.uniform(0, side, (n, 2))
    speed = rng.uniform(0.5, 1.5, n)
    heading = rng.uniform(-math.pi, math.pi, n)
    dt = 1.0 / RATE_HZ
    rx = ry = ryaw = 0.0
    out = []
    for k in range(frames):
        t = k * dt
        heading += rng.normal(0, 0.5 * math.sqrt(dt), n)
        vel = np.stack([np.cos(heading), np.sin(heading)], 1) * speed[:, None]
        pos += vel * dt
        for axis in (0, 1):                       # bounce off the walls
            low, high = pos[:, axis] < 0, pos[:, axis] > side
            pos[low | high, axis] = np.clip(pos[low | high, axis], 0, side)
            heading[low | high] = (math.pi - heading[low | high]) if axis == 0 else -heading[low | high]
        seen = rng.random(n) > 0.05
        noisy = pos + rng.normal(0, 0.03, (n, 2))
        tokens = [Token("person", 0.9, BOX, t, position=(float(x), float(y), 0.0), hist_peak=int(h))
                  for (x, y), h, s in zip(noisy, rng.integers(90, 110, n), seen) if s]
        ryaw += 0.2 * dt
        rx += 0.5 * dt * math.cos(ryaw)
        ry += 0.5 * dt * math.sin(ryaw)
        out.append((t, tokens, RobotState(rx, ry, ryaw, 0.5, 0.2, t)))
    return out


def measure(n: int, frames: int, warmup: int, cfg) -> dict:
    pipe = build_pipeline(cfg)
    policy = make_policy(params=cfg.policy, threshold_m=cfg.collision.threshold_m)
    stages = {"tracking": [], "prediction": [], "decision": [], "total": []}
    n_tracks = []
    clock = time.perf_counter
    frames_in = scenario(n, frames + warmup)
    freeze_startup_heap()  # as the perception node does after start-up (supervisor/process_tuning.py)
    for k, (t, tokens, robot) in enumerate(frames_in):
        t0 = clock()
        tracks = pipe.tracker.update(tokens, t)
        t1 = clock()
        forecasts = pipe.forecaster.forecast(tracks, robot, t)
        t2 = clock()
        policy.decide(tracks, forecasts, robot)
        t3 = clock()
        if k >= warmup:
            for name, v in (("tracking", t1 - t0), ("prediction", t2 - t1), ("decision", t3 - t2),
                            ("total", t3 - t0)):
                stages[name].append(v * 1e3)
            n_tracks.append(len(tracks))
    return {name: (float(np.median(v)), float(np.percentile(v, 99))) for name, v in stages.items()} | {
        "tracks": float(np.mean(n_tracks))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--objects", default="1,10,100")
    ap.add_argument("--tracker", default=None, help="kalman | paper (default: the config's)")
    ap.add_argument("--config", default=None)
    args = ap.parse_args(argv)
    cfg = load(args.config)
    if args.tracker:
        cfg = cfg.model_copy(update={"tracker": cfg.tracker.model_copy(update={"kind": args.tracker})})
    print(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, tracker {cfg.tracker.kind}, predictor {cfg.prediction.kind}, "
          f"policy {cfg.policy.kind}, {args.frames} frames at {RATE_HZ:g} Hz\n")
    print("| objects | tracks | tracking | prediction + collision | decision | total | total per object |")
    print("|---|---|---|---|---|---|---|")
    for n in (int(x) for x in args.objects.split(",")):
        r = measure(n, args.frames, args.warmup, cfg)
        cell = lambda s: f"{r[s][0]:.3f} / {r[s][1]:.3f}"  # noqa: E731
        print(f"| {n} | {r['tracks']:.0f} | {cell('tracking')} | {cell('prediction')} | {cell('decision')} "
              f"| {cell('total')} | {r['total'][0] / n:.3f} |")
    print("\n(median / p99, ms per frame)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""In-view reaction time of the default stack by camera rate and detector cap, over more seeds than the bench.

``deepspatial bench --seeds 3`` has about ten in-view reactions per row, too few to tell a 30 ms change
from the seed's sensor noise. This runs the four scenarios that have them (head_on, turning_person,
crossing_after_turn, office_loop) over ``--seeds`` seeds for each setting: 15 Hz, 30 Hz detecting every
frame, 30 Hz with ``detector.max_rate_hz`` 15 (every other frame coasted), and prints the median, mean and
count of the reactions, the collisions and the unnecessary stops. Seeds start at ``--first-seed`` (3: not
the bench's 0-2).
``--config`` runs another configuration (default: config/default.yaml).
Usage: ``python -m benchmarks.reaction_by_rate [--seeds 20] [--jobs 2] [--config FILE]``.
"""
from __future__ import annotations

import argparse
import tempfile
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from sim.bench import metrics
from sim.runner import RunConfig, run
from sim.stack import StackSupervisor
from sim.world import scenarios
from supervisor import config

SCENARIOS = ("head_on", "turning_person", "crossing_after_turn", "office_loop")
SETTINGS = ((15.0, 0.0), (30.0, 0.0), (30.0, 15.0))   # (camera Hz, detector.max_rate_hz)


def one_run(job: tuple[config.Config, str, float, float, int]) -> tuple[float, float, list[float], int, int]:
    base, name, camera_hz, cap_hz, seed = job
    cfg = config.merge(base, {"detector": {"max_rate_hz": cap_hz}, "recording": {"enabled": False}})
    with tempfile.TemporaryDirectory() as tmp:
        sup = StackSupervisor(cfg, Path(tmp) / "events.sqlite")
        try:
            log = run(scenarios.get(name), sup, RunConfig(seed=seed, camera_hz=camera_hz, mount=sup.mount()))
        finally:
            sup.close()
    m = metrics.summarize(log)
    return camera_hz, cap_hz, list(m.seen_reaction_times_s), m.collisions, m.unnecessary_stops


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    args = ap.parse_args()
    base = config.load(args.config)
    jobs = [(base, n, hz, cap, s) for s in range(args.first_seed, args.first_seed + args.seeds) for n in SCENARIOS
            for hz, cap in SETTINGS]
    with Pool(args.jobs) as pool:
        results = pool.map(one_run, jobs, chunksize=1)
    print(f"{len(SCENARIOS)} scenarios x {args.seeds} seeds (from {args.first_seed}), {args.config or 'default stack'}")
    print(f"{'camera':>7s} {'detector cap':>13s} {'reactions':>10s} {'median s':>9s} {'mean s':>7s} {'collisions':>11s} "
          f"{'unnecessary':>12s}")
    for hz, cap in SETTINGS:
        mine = [(times, col, unneeded) for h, c, times, col, unneeded in results if (h, c) == (hz, cap)]
        rs = [t for times, _, _ in mine for t in times]
        collisions = sum(col for _, col, _ in mine)
        unnecessary = sum(unneeded for _, _, unneeded in mine)
        print(f"{hz:5.0f} Hz {('none' if cap == 0 else f'{cap:g} Hz'):>13s} {len(rs):10d} {np.median(rs):9.3f} "
              f"{np.mean(rs):7.3f} {collisions:11d} {unnecessary:12d}")


if __name__ == "__main__":
    main()

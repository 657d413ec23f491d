"""How much faster than real time the simulator runs: token sensor + pass-through, and the real stack.

Prints, per scenario, the simulated duration, the wall time and the real-time factor for (a) no
supervisor and (b) the real stack (egomotion, tracker, predictor, policy, state machine, gate and the
SQLite event log, through ``sim.stack``). Usage: ``python -m benchmarks.sim_speed [--seeds N]``.
"""
from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

from sim.bench.baselines import PassThrough
from sim.runner import RunConfig, run
from sim.stack import StackSupervisor
from sim.world import scenarios
from supervisor.config import Config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"{'scenario':22s} {'sim s':>7s} {'none: wall s':>13s} {'x real':>7s} {'stack: wall s':>14s} {'x real':>7s}")
    factors_none, factors_stack = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for name in scenarios.SCENARIOS:
            sc = scenarios.get(name)
            wall_none = wall_stack = sim_s = sim_stack = 0.0
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                log = run(sc, PassThrough(), RunConfig(seed=seed))
                wall_none += time.perf_counter() - t0
                sim_s += log.t_s[-1]
                sup = StackSupervisor(Config(), Path(tmp) / f"{name}_{seed}.sqlite")
                t0 = time.perf_counter()
                log_stack = run(sc, sup, RunConfig(seed=seed, mount=sup.mount()))
                wall_stack += time.perf_counter() - t0
                sim_stack += log_stack.t_s[-1]
                sup.close()
            factors_none.append(sim_s / wall_none)
            factors_stack.append(sim_stack / wall_stack)
            print(f"{name:22s} {sim_s / args.seeds:7.1f} {wall_none / args.seeds:13.2f} {factors_none[-1]:7.0f} "
                  f"{wall_stack / args.seeds:14.2f} {factors_stack[-1]:7.0f}")
    print(f"median real-time factor: none {statistics.median(factors_none):.0f}x, "
          f"real stack {statistics.median(factors_stack):.0f}x")


if __name__ == "__main__":
    main()

"""``python -m sim``: run one scenario at simulated time and print its SPEC 9.3 metrics as JSON.

    python -m sim --list
    python -m sim --scenario head_on --supervisor none
    python -m sim --scenario head_on --supervisor circle --radius 1.5
    python -m sim --scenario turning_person --supervisor stack --policy paper --seed 2 --log run.json
    python -m sim --replay $DEEPSPATIAL_UCY_DIR/students001.txt --frame-rate 25 --supervisor stack
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Optional, Sequence


def main(argv: Optional[Sequence[str]] = None) -> int:
    from sim.bench import metrics
    from sim.world import scenarios
    from sim.bench.baselines import PassThrough, StopCircle
    from sim.runner import RunConfig, run

    ap = argparse.ArgumentParser(prog="python -m sim", description=__doc__.splitlines()[0])
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    ap.add_argument("--scenario", default="head_on")
    ap.add_argument("--replay", default=None, help="a 'frame ped_id x y' file: replay its farthest walker across the route")
    ap.add_argument("--frame-rate", type=float, default=25.0, help="frame rate of the --replay file (Hz)")
    ap.add_argument("--lead", type=float, default=0.0, help="--replay: cross this many seconds before the robot")
    ap.add_argument("--supervisor", choices=["none", "circle", "stack"], default="stack")
    ap.add_argument("--radius", type=float, default=1.0, help="stop circle radius (m)")
    ap.add_argument("--policy", default=None, help="stack: policy name (default: the config's)")
    ap.add_argument("--config", default=None, help="stack: YAML config (default: config/default.yaml)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--horizon", type=float, default=5.0, help="largest horizon for the metrics (s)")
    ap.add_argument("--log", default=None, help="write the run log (JSON) here")
    args = ap.parse_args(argv)

    if args.list:
        for name, make in {**scenarios.SCENARIOS, **scenarios.EXTRA}.items():
            sc = make()
            print(f"{name:22s} collides without supervisor: {'yes' if sc.collides_unsupervised else 'no ':3s}  "
                  f"{sc.description}")
        return 0
    try:
        sc = (scenarios.replay_crossing(args.replay, args.frame_rate, lead_s=args.lead) if args.replay
              else scenarios.get(args.scenario))
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    config = RunConfig(seed=args.seed)
    stack, label = None, args.supervisor
    with tempfile.TemporaryDirectory() as tmp:
        if args.supervisor == "none":
            supervise = PassThrough()
        elif args.supervisor == "circle":
            supervise = StopCircle(args.radius)
        else:
            from sim.stack import StackSupervisor
            from supervisor.config import ConfigError, load, merge

            try:
                cfg = load(args.config)
                if args.policy:
                    cfg = merge(cfg, {"policy": {"name": args.policy}})
            except ConfigError as err:
                print(f"error: {err}", file=sys.stderr)
                return 2
            stack = supervise = StackSupervisor(cfg, Path(tmp) / "events.sqlite")
            label = f"stack:{cfg.policy.name}"
            config = RunConfig(seed=args.seed, mount=stack.mount())
        try:
            log = run(sc, supervise, config)
        finally:
            if stack is not None:
                stack.close()
        out = metrics.summarize(log, args.horizon).as_dict()
        out["supervisor"] = label
        if stack is not None:
            out["events"] = len(stack.history.query(kind="collision", limit=1000))
    if args.log:
        log.save(args.log)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

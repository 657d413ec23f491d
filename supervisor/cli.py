"""`deepspatial ...`: the command line. Each subcommand registers itself with a small function here
and imports its implementation lazily, so `deepspatial --help` stays fast and ROS-free."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Callable, Optional, Sequence


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _cmd_config(sub) -> None:
    p = sub.add_parser("config", help="validate a config file and print the effective configuration")
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")

    def run(args) -> int:
        from supervisor.config import load

        print(json.dumps(load(args.config).model_dump(), indent=2))
        return 0

    p.set_defaults(run=run)


def _cmd_eval_trajectories(sub) -> None:
    p = sub.add_parser("eval-trajectories", help="score a predictor on a real pedestrian file (SPEC 9.1)")
    p.add_argument("file", help="whitespace-separated 'frame ped_id x y' file (UCY/ETH form)")
    p.add_argument("--frame-rate", type=float, required=True, help="frames per second (time = frame / HZ)")
    p.add_argument("--method", default="default", help="default | cv | paper | ca")
    p.add_argument("--association", choices=["oracle", "tracker"], default="oracle")
    p.add_argument("--history", type=int, default=8)
    p.add_argument("--horizons", type=_floats, default=[1.0, 3.0, 5.0])
    p.add_argument("--config", default=None)

    def run(args) -> int:
        from perception.evaluation import evaluate_file
        from supervisor.config import load

        result = evaluate_file(
            args.file, frame_rate=args.frame_rate, method=args.method, association=args.association,
            history=args.history, horizons=args.horizons, config=load(args.config),
        )
        print(json.dumps(result))
        return 0

    p.set_defaults(run=run)


#: Every subcommand, in the order `--help` lists them.
COMMANDS: list[Callable] = [_cmd_config, _cmd_eval_trajectories]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="deepspatial", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for register in COMMANDS:
        register(sub)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    from supervisor.config import ConfigError

    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except ConfigError as err:
        print(f"deepspatial: config error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())

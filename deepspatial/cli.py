"""`deepspatial ...`: the command line. Each subcommand registers itself with a small function here
and imports its implementation lazily, so `deepspatial --help` stays fast and ROS-free."""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence


class _Parser(argparse.ArgumentParser):
    """argparse that ends bad usage with ONE line (the cause, then where the help is), exit 2: the usage block
    argparse prints first hides the line that matters."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


class CliError(Exception):
    """A failure already worded for the operator: ``main`` prints it as one line and exits with ``code``
    (2: bad input, 1: the command failed)."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


def check_port_free(host: str, port: int) -> None:
    """Raise CliError when ``port`` is taken on ``host`` (0 is always free): said before anything starts,
    instead of uvicorn's traceback half way through the start-up."""
    import errno
    import socket

    if not port:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, int(port)))
        except OSError as err:
            if err.errno == errno.EADDRINUSE:
                raise CliError(f"port {port} is in use: --port 0 picks a free one") from None
            raise CliError(f"cannot listen on {host}:{port} ({err.strerror}): --port 0 picks a free one") from None


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _cmd_config(sub) -> None:
    p = sub.add_parser("config", help="validate a config file and print the effective configuration")
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    p.add_argument("--ros-params", action="store_true",
                   help="print a ROS 2 params file (ros__parameters) for --ros-args --params-file instead of JSON")
    p.add_argument("--use-sim-time", action="store_true", help="with --ros-params: use_sim_time: true (Gazebo, bags)")
    p.add_argument("--liveness", action="store_true",
                   help="print which settings change live and which need a restart (the README's table)")

    def run(args) -> int:
        from supervisor.config import liveness_table, load

        cfg = load(args.config)
        if args.liveness:
            sys.stdout.write(liveness_table())
        elif args.ros_params:
            from supervisor.params_file import dump

            sys.stdout.write(dump(cfg, use_sim_time=args.use_sim_time))
        else:
            print(json.dumps(cfg.model_dump(), indent=2))
        return 0

    p.set_defaults(run=run)


#: Median walking speeds outside this (m/s) mean the frame rate does not match the file's frame numbers (0.3, not
#: 0.1: zara01 read at 2.5 Hz instead of 25, the likely slip, walks at a median 0.12 m/s).
PLAUSIBLE_WALK_MPS = (0.3, 3.0)


def median_walk_speed(path: str, frame_rate: float) -> Optional[float]:
    """The median speed of the file's walkers between consecutive annotations (m/s), at ``frame_rate``."""
    import numpy as np

    from perception.evaluation import load_trajectories

    data = load_trajectories(path)
    speeds = []
    for ped in np.unique(data[:, 1]):
        rows = data[data[:, 1] == ped]
        rows = rows[np.argsort(rows[:, 0])]
        dt = np.diff(rows[:, 0]) / frame_rate
        ok = dt > 0
        speeds.extend(np.hypot(*np.diff(rows[:, 2:4], axis=0)[ok].T) / dt[ok])
    return float(np.median(speeds)) if speeds else None


def _eval_table(results: list[dict]) -> str:
    """Mean / median displacement error per horizon, one row per method (the cv baseline first)."""
    horizons = list(results[0]["horizons"])
    head = f"{'method':<12} {'scored':>7} " + " ".join(f"{h + ' s mean/median (m)':>22}" for h in horizons)
    lines = [head]
    for r in results:
        cells = " ".join(f"{r['horizons'][h]['mean_m']:>12.3f} / {r['horizons'][h]['median_m']:<7.3f}"
                         for h in horizons)
        lines.append(f"{r['method']:<12} {r['scored']:>7} {cells}".rstrip())
    return "\n".join(lines)


def _cmd_eval_trajectories(sub) -> None:
    p = sub.add_parser("eval-trajectories", help="score a predictor on a real pedestrian file, beside the "
                                                 "constant-velocity baseline")
    p.add_argument("file", help="whitespace-separated 'frame ped_id x y' file (UCY/ETH form, x y in metres)")
    p.add_argument("--frame-rate", type=float, required=True,
                   help="frames per second of the file's frame numbers, Hz (time = frame / HZ; UCY: 25)")
    p.add_argument("--method", default="default", help="default | cv | ca | paper | damped | kalman_cv")
    p.add_argument("--association", choices=["oracle", "tracker"], default="oracle",
                   help="oracle: the file's ids; tracker: the project's tracker associates the points")
    p.add_argument("--history", type=int, default=8, help="annotations of past track each forecast sees (count)")
    p.add_argument("--horizons", type=_floats, default=None,
                   help="seconds ahead, comma-separated (default: the config's prediction.horizons_s)")
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    p.add_argument("--odometry", default=None, metavar="FILE",
                   help="'frame x y yaw' rows (m, rad): the observer's base_link pose in odom "
                        "(then FILE's x y are in base_link)")
    p.add_argument("--format", choices=["table", "json"], default="table",
                   help="table (default) or json (one object per method, the baseline first)")

    def run(args) -> int:
        from perception.evaluation import evaluate_file
        from supervisor.config import load
        from supervisor.perception_factory import pipeline_params

        if not (math.isfinite(args.frame_rate) and args.frame_rate > 0):
            raise CliError(f"--frame-rate must be a positive number of Hz, got {args.frame_rate}", 2)
        params = pipeline_params(load(args.config))
        methods = ["cv"] + ([args.method] if args.method != "cv" else [])
        try:
            speed = median_walk_speed(args.file, args.frame_rate)
            results = [evaluate_file(args.file, frame_rate=args.frame_rate, method=m, association=args.association,
                                     history=args.history, horizons=args.horizons or params.prediction.horizons_s,
                                     config=params, odometry=args.odometry) for m in methods]
        except (ValueError, OSError) as err:
            raise CliError(str(err), 2) from None
        low, high = PLAUSIBLE_WALK_MPS
        if speed is not None and not low <= speed <= high:
            print(f"deepspatial eval-trajectories: warning: the median walking speed is {speed:.2f} m/s at "
                  f"--frame-rate {args.frame_rate:g} (people walk {low:g}-{high:g} m/s): is the rate the file's? "
                  f"(e.g. --frame-rate 2.5 on 25 fps numbering)", file=sys.stderr)
        if args.format == "json":
            print(json.dumps(results, indent=2))
        else:
            print(f"{Path(args.file).name}: {results[0]['samples']} samples at {args.frame_rate:g} Hz, "
                  f"association {args.association}, median walking speed "
                  + (f"{speed:.2f} m/s" if speed is not None else "-"))
            print(_eval_table(results))
            print("displacement error at each horizon, metres (lower is better); cv = constant velocity")
        return 0

    p.set_defaults(run=run)


def _cmd_detect(sub) -> None:
    p = sub.add_parser("detect", help="run the detector on images: one JSON line per image on stdout, "
                                      "a summary line on stderr")
    p.add_argument("images", nargs="+", metavar="IMAGE",
                   help="image files (PNG, JPEG, ...), directories of them, or quoted globs ('photos/*.jpg')")
    p.add_argument("--save", metavar="DIR", default=None,
                   help="write annotated copies (<name>_det.png: boxes with class and score) here")
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    p.add_argument("--model", default=None, help="ONNX model file (overrides detector.model_path)")

    def run(args) -> int:
        from perception.detector import DetectorError
        from supervisor.config import load, merge
        from deepspatial.detect_images import detect_files
        from deepspatial.model_store import open_detector

        config = load(args.config)
        if args.model:
            config = merge(config, {"detector": {"model_path": args.model}})
        try:
            detector = open_detector(config.detector)
        except DetectorError as err:
            print(f"deepspatial: detector: {err}", file=sys.stderr)
            return 2
        return detect_files(detector, args.images, sys.stdout, args.save, summary=sys.stderr)

    p.set_defaults(run=run)


def _cmd_model(sub) -> None:
    p = sub.add_parser("model", help="the detector model: where it is resolved from, download the default")
    actions = p.add_subparsers(dest="action", required=True)
    path = actions.add_parser("path", help="print the model path that would be used (config, env, cache)")
    path.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    fetch = actions.add_parser("fetch", help="download the default model into the user cache, checking sha256")
    fetch.add_argument("--url", default=None, help="download address (default: the one in PROVENANCE.md)")
    fetch.add_argument("--sha256", default=None, help="expected digest (default: the default model's)")
    fetch.add_argument("--dest", default=None, help="target file (default: the user cache path)")
    fetch.add_argument("--force", action="store_true", help="download even if a matching file is there")
    quant = actions.add_parser("quantize", help="write an int8 copy of the model, calibrated on real photos "
                                                "(needs the sim extra: scikit-image)")
    quant.add_argument("--config", default=None, help="YAML file: the model and input size to start from")
    quant.add_argument("--input-size", type=int, default=None,
                       help="square network input N x N (default: the config's input_size and input_aspect)")
    quant.add_argument("--out", required=True, help="the int8 model file to write")

    def run(args) -> int:
        from perception.detector import DetectorError
        from deepspatial import model_store as ms

        if args.action == "path":
            from supervisor.config import load

            try:
                print(ms.resolve_model_path(load(args.config).detector.model_path))
            except DetectorError as err:
                print(f"deepspatial: {err}", file=sys.stderr)
                return 1
            return 0
        if args.action == "quantize":
            from deepspatial.quantize import quantize
            from supervisor.config import load

            try:
                det = load(args.config).detector
                out = quantize(ms.resolve_model_path(det.model_path), args.out, args.input_size or det.input_size,
                               det.input_aspect if args.input_size is None else 1.0)
            except (DetectorError, ValueError) as err:
                print(f"deepspatial: model quantize: {err}", file=sys.stderr)
                return 1
            print(out)
            return 0
        try:
            dest = ms.fetch_model(dest=args.dest, url=args.url or ms.DEFAULT_MODEL_URL,
                                  sha256=args.sha256 or ms.DEFAULT_MODEL_SHA256, force=args.force)
        except ms.FetchError as err:
            print(f"deepspatial: model fetch: {err}", file=sys.stderr)
            return 1
        print(dest)
        return 0

    p.set_defaults(run=run)


_EVENT_ACTIONS = {
    "summary": "DeepSpatial Table II: per horizon, the episode count and mean / min / max",
    "list": "one line per event, oldest first (times from the run's start for a simulated log)",
    "show": "one event: a titled summary with its snapshot abridged (--format json: the whole row)",
    "plot": "a PNG of one collision episode: paths, forecasts, distances",
    "export": "the filtered rows as CSV or JSON with their snapshots, or the episodes' MCAP recordings",
    "serve": "the dashboard and event pages over a finished log, read-only",
    "ship": "this log to the fleet database (fleet/)",
}


def _cmd_events(sub) -> None:
    p = sub.add_parser("events", help="review the event log: summary, list, show, plot, export, serve, ship",
                       description="Review an event log. Without --db: events.path of the config, or when that "
                                   "file does not exist the newest run's log under runs/.")
    common = _Parser(add_help=False)
    common.add_argument("--db", default=None,
                        help="SQLite event log (default: events.path of the config, else the newest runs/*/events.sqlite)")
    common.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    window = _Parser(add_help=False)
    window.add_argument("--since", type=float, default=None, help="start stamp >= SECONDS")
    window.add_argument("--until", type=float, default=None, help="start stamp <= SECONDS")
    window.add_argument("--class", dest="class_name", default=None, help="only this class (e.g. person)")
    window.add_argument("--track", type=int, default=None, help="only this track id")
    rows = _Parser(add_help=False)
    rows.add_argument("--kind", default=None, help="collision | transition | fault | config | command | reset | "
                                                   "clock | lifecycle | retention | unseen_ground")
    rows.add_argument("--horizon", type=float, default=None, help="horizon in seconds (0 = now)")
    rows.add_argument("--after-id", type=int, default=None, help="events after this id (paging)")
    rows.add_argument("--limit", type=int, default=None, help="at most this many events")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    mk = lambda name, *parents: actions.add_parser(name, help=_EVENT_ACTIONS[name], description=_EVENT_ACTIONS[name],
                                                   parents=[common, *parents])
    mk("summary", window).add_argument("--format", choices=["text", "json"], default="text")
    mk("list", window, rows).add_argument("--format", choices=["text", "json"], default="text")
    for name in ("show", "plot"):
        q = mk(name)
        q.add_argument("event_id", type=int, metavar="ID", help="the event id (see events list)")
        if name == "show":
            q.add_argument("--format", choices=["text", "json"], default="text")
        else:
            q.add_argument("--output", "-o", default=None, help="the PNG (default event-ID.png)")
    q = mk("export", window, rows)
    q.add_argument("--format", choices=["csv", "json", "mcap"], default="json",
                   help="csv | json (default) | mcap (the recordings, into -o DIR)")
    q.add_argument("--id", dest="only_id", type=int, default=None, help="--format mcap: this event's only")
    q.add_argument("--output", "-o", default=None,
                   help="write to FILE instead of stdout (mcap: a DIR, default recordings/)")
    q = mk("serve")
    q.add_argument("--port", type=int, default=8080, help="the dashboard's port (default 8080; 0 = a free one)")
    q.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    from fleet.cli import add_ship_arguments

    add_ship_arguments(mk("ship"))  # ship: this log to the fleet (fleet/)

    def run(args) -> int:
        from supervisor.config import load

        cfg = load(args.config)
        if args.action == "ship":
            from fleet.cli import ship

            return ship(args, cfg)
        return _events(args, cfg)

    p.set_defaults(run=run)


def _event_log_path(db: Optional[str], configured: str) -> Path:
    """``--db``, else the configured log, else (when that does not exist) the newest ``runs/*/events.sqlite``."""
    if db:
        return Path(db)
    if Path(configured).exists():
        return Path(configured)
    runs = sorted(Path("runs").glob("*/events.sqlite"), key=lambda f: f.stat().st_mtime)
    if runs:
        return runs[-1]
    raise CliError(f"no event log at {configured} and none under runs/: --db PATH names one "
                   "(deepspatial demo writes runs/demo-*/events.sqlite)", 2)


def _open_log(path: Path, recordings_dir):
    """The reader, once the file is known to be an event log (one line otherwise, exit 2)."""
    import sqlite3

    from supervisor.events.reader import EventReader

    if not path.exists():
        raise CliError(f"{path}: no such file: --db names the event log (e.g. runs/demo-*/events.sqlite)", 2)
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as err:
        raise CliError(f"{path}: {err.strerror}", 2) from None
    if head != b"SQLite format 3\x00":
        raise CliError(f"{path} is not a DeepSpatial event log (not an SQLite database)", 2)
    log = EventReader(path, recordings_dir=recordings_dir)
    try:
        log.query(limit=1)
    except (sqlite3.DatabaseError, Exception) as err:  # noqa: BLE001 - an SQLite file of another program
        raise CliError(f"{path} is not a DeepSpatial event log ({' '.join(str(err).split())})", 2) from None
    return log


def _check_filters(args, log) -> None:
    """Refuse an unknown kind, class or horizon with the valid ones (a typo must not read as 'no events')."""
    import sqlite3
    from contextlib import closing

    from supervisor.events.records import KINDS

    if getattr(args, "kind", None) is not None and args.kind not in KINDS:
        raise CliError(f"unknown --kind {args.kind!r}: one of {', '.join(KINDS)}", 2)
    with closing(sqlite3.connect(f"file:{Path(log.path).resolve()}?mode=ro", uri=True)) as conn:
        classes = sorted(r[0] for r in conn.execute("SELECT DISTINCT class_name FROM events "
                                                    "WHERE class_name IS NOT NULL"))
        horizons = sorted(r[0] for r in conn.execute("SELECT DISTINCT horizon_s FROM events "
                                                     "WHERE horizon_s IS NOT NULL"))
    if getattr(args, "class_name", None) is not None and args.class_name not in classes:
        raise CliError(f"no class {args.class_name!r} in this log: {', '.join(classes) or 'none logged'}", 2)
    if getattr(args, "horizon", None) is not None and args.horizon not in horizons:
        raise CliError(f"no horizon {args.horizon:g} s in this log: "
                       f"{', '.join(f'{h:g}' for h in horizons) or 'none logged'}", 2)


def _events(args, cfg) -> int:
    """The reading actions of ``deepspatial events``: the log named (on stderr), its filters checked."""
    from supervisor.events.report import format_event, format_list, format_summary
    from supervisor.events.schema import EventLogError

    path = _event_log_path(args.db, cfg.events.path)
    log = _open_log(path, cfg.recording.dir)
    print(f"event log: {path}", file=sys.stderr)
    _check_filters(args, log)
    if args.action == "serve":
        return _serve(log, cfg, args.host, args.port)
    window = dict(since_s=getattr(args, "since", None), until_s=getattr(args, "until", None),
                  class_name=getattr(args, "class_name", None), track_id=getattr(args, "track", None))
    filters = dict(window, kind=getattr(args, "kind", None), horizon_s=getattr(args, "horizon", None),
                   after_id=getattr(args, "after_id", None))
    try:
        if args.action == "summary":
            rows = log.summary(**window)
            print(json.dumps(rows, indent=2) if args.format == "json" else format_summary(rows))
        elif args.action == "list":
            rows = log.query(**filters, limit=args.limit or 100)
            print(json.dumps(rows, indent=2) if args.format == "json" else format_list(rows))
        elif args.action in ("show", "plot"):
            row = log.get(args.event_id)
            if row is None:
                raise CliError(f"no event {args.event_id} in {path}: events list shows the ids", 2)
            if args.action == "plot":
                if row["kind"] != "collision":
                    raise CliError(f"event {args.event_id} is a {row['kind']} event: only collision episodes "
                                   "have a plot (events list --kind collision)", 2)
                return _plot(row, args.output or f"event-{args.event_id}.png", log.recordings_dir)
            print(json.dumps(row, indent=2) if args.format == "json" else format_event(row))
        elif args.format == "mcap":
            return _export_recordings(log, filters, args.only_id, args.output or "recordings", args.limit)
        else:
            chunks = log.export(args.format, **filters, limit=args.limit)
            out = _export_file(args.output) if args.output else sys.stdout
            try:
                for chunk in chunks:
                    out.write(chunk)
            finally:
                if args.output:
                    out.close()
    except (EventLogError, ValueError, OSError) as err:
        raise CliError(str(err)) from None
    return 0


def _serve(log, cfg, host: str, port: int) -> int:
    from deepspatial.serve_log import serve

    check_port_free(host, port)
    return serve(log, cfg, host, port, sys.stderr)


def _export_file(path: str):
    """The export's output file (text), created 0600 and never written through a symlink."""
    import io

    from supervisor.private_files import open_private

    try:
        return io.TextIOWrapper(open_private(path), encoding="utf-8", newline="")
    except OSError as err:
        raise OSError(f"{path}: {'a symlink: refused' if Path(path).is_symlink() else err.strerror}") from None


def _plot(row: dict, out: str, root) -> int:
    from supervisor.recording.plot import plot_episode
    from supervisor.recording.reading import RecordingError, read_recording

    rec = None
    if row.get("recording"):
        try:
            rec = read_recording(row["recording"], frames=False, root=root)
        except RecordingError as err:
            print(f"deepspatial: {err}; drawing from the navigation snapshot", file=sys.stderr)
    drawn = plot_episode(row, rec, out)
    print(f"wrote {drawn['path']} ({drawn['source']}: {len(drawn['tracks'])} track(s), "
          f"{drawn['forecasts']} forecast point(s))")
    return 0


def _export_recordings(log, filters: dict, only_id, out_dir: str, limit) -> int:
    """Copy the episodes' MCAP recordings into ``out_dir`` (one file per recording, named by its first event).
    Only a recording under the log's recordings folder is copied, never onto a symlink in ``out_dir``."""
    import shutil
    from pathlib import Path

    from supervisor.private_files import open_private
    from supervisor.recording.reading import RecordingError, recording_path

    rows = [log.get(only_id)] if only_id is not None else log.query(**{**filters, "kind": "collision"},
                                                                      limit=limit or 10000)
    rows = [r for r in rows if r is not None]
    if only_id is not None and not rows:
        print(f"deepspatial: no event {only_id}", file=sys.stderr)
        return 1
    dest = Path(out_dir)
    dest.mkdir(parents=True, exist_ok=True)
    copied, missing, refused = {}, 0, 0
    for r in rows:
        src = r.get("recording")
        if not src or src in copied:
            continue
        try:
            path = recording_path(src, log.recordings_dir)
        except RecordingError as err:
            print(f"deepspatial: event {r['id']}: {err}", file=sys.stderr)
            refused += 1
            continue
        if not path.is_file():
            missing += 1
            continue
        target = dest / f"event-{r['id']}-{path.name}"
        if target.is_symlink():
            print(f"deepspatial: {target} is a symlink: refused (nothing written through it)", file=sys.stderr)
            refused += 1
            continue
        with open(path, "rb") as f_in, open_private(target) as f_out:
            shutil.copyfileobj(f_in, f_out)
        copied[src] = target
    for target in copied.values():
        print(target)
    print(f"{len(copied)} recording(s) exported to {dest}" + (f"; {missing} no longer on disk" if missing else "")
          + (f"; {refused} refused" if refused else ""), file=sys.stderr)
    return 0 if (copied or not rows) and not refused else 1


def _cmd_run(sub) -> None:
    p = sub.add_parser("run", help="run perception + supervision (ROS 2), or one side with --only")
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    p.add_argument("--only", choices=["perception", "supervisor"], default=None,
                   help="run one side (perception on the camera computer, supervisor beside the base)")
    p.add_argument("--api", action=argparse.BooleanOptionalAction, default=None,
                   help="serve the REST API (default: api.enabled of the config)")
    p.add_argument("--managed", action="store_true",
                   help="lifecycle nodes (nav2_lifecycle_manager: configure, then activate): the supervisor "
                        "gates and perception detects only while active")
    p.add_argument("--port", type=int, default=None, help="API / dashboard port (default api.port; 0 = a free one)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warn", "error"],
                   help="the nodes' ROS log level (default info: the bring-up, topics, API address, states)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                   help="the rest goes to ROS (e.g. --ros-args -r cmd_vel:=/base/cmd_vel)")

    def run(args) -> int:
        from supervisor.config import load, merge
        from deepspatial.run import log_intent, ros_missing, run as run_nodes

        cfg = load(args.config)
        if args.port is not None:
            cfg = merge(cfg, {"api": {"port": args.port}})
        if (cfg.api.enabled if args.api is None else args.api) and args.only != "perception":
            check_port_free(cfg.api.host, cfg.api.port)
        missing = ros_missing(quick=True)   # no ROS at all: only the one line that says what to source
        if missing:
            raise CliError(missing, 2)
        log_intent(cfg, args.only, args.api, args.config, args.log_level)  # then: ROS takes a second to import
        missing = ros_missing()
        if missing:
            raise CliError(missing, 2)
        return run_nodes(cfg, only=args.only, api=args.api, ros_args=args.ros_args, managed=args.managed,
                         log_level=args.log_level, config_path=args.config, announced=True)

    p.set_defaults(run=run)


def _cmd_replay(sub) -> None:
    p = sub.add_parser("replay", help="run the pipeline and the supervisor on a recorded bag (rosbag2 or MCAP)")
    p.add_argument("bag", help="a rosbag2 folder (sqlite3 or mcap storage) or an .mcap file holding the colour "
                               "and depth Image topics, camera_info and odom (cmd_in optional)")
    p.add_argument("--db", default=None, help="event log to write (default: <bag name>_replay.sqlite here)")
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, default=1.0, help="times the bag's pace (default 1.0)")
    pace.add_argument("--fast", action="store_true", help="as fast as the machine goes")
    p.add_argument("--topic", action="append", default=[], metavar="KIND=NAME",
                   help="remap: color, depth, camera_info, odom or cmd_in (e.g. --topic odom=/t265/odom)")
    p.add_argument("--constant-cmd", type=float, default=0.3,
                   help="m/s forward when the bag has no navigation command (default 0.3)")
    p.add_argument("--cmd-hz", type=float, default=20.0, help="rate of that constant command (default 20)")

    def run(args) -> int:
        from perception.detector import DetectorError
        from deepspatial.model_store import open_detector
        from deepspatial.replay import ReplayError, check_bag, replay
        from supervisor.config import load, merge
        from supervisor.events.report import format_summary

        names = {"color": "color_topic", "depth": "depth_topic", "camera_info": "camera_info_topic",
                 "odom": "odom_topic", "cmd_in": "cmd_in_topic"}
        remap = {}
        for item in args.topic:
            kind, _, name = item.partition("=")
            if kind not in names or not name:
                print(f"deepspatial: replay: --topic {item!r}: expected KIND=NAME, KIND one of "
                      f"{', '.join(names)}", file=sys.stderr)
                return 2
            remap[names[kind]] = name
        if not (args.fast or (math.isfinite(args.rate) and args.rate > 0)):
            print(f"deepspatial: replay: --rate must be a positive number, got {args.rate}", file=sys.stderr)
            return 2
        bag = Path(args.bag)
        db = Path(args.db) if args.db else Path(f"{bag.stem}_replay.sqlite")
        try:
            cfg = merge(load(args.config), {"ros": remap})
            check_bag(bag, cfg)   # before the model: a wrong path says so even where no model is installed
            result = replay(bag, cfg, open_detector(cfg.detector), db, rate=None if args.fast else args.rate,
                            cmd_hz=args.cmd_hz, constant_cmd_mps=args.constant_cmd, out=sys.stderr)
        except (ReplayError, DetectorError) as err:
            print(f"deepspatial: replay: {err}", file=sys.stderr)
            return 2
        from supervisor.events.reader import EventReader

        print(f"replayed {bag}: {result.duration_s:.1f} s of bag, {result.frames} frames "
              f"({result.dropped_frames} dropped), {result.commands} commands"
              + (" (constant: the bag has no navigation command)" if result.constant_command else "")
              + ("; skipped (could not use): " + ", ".join(f"{n} {k}" for k, n in result.skipped.items())
                 if result.skipped else ""))
        print(format_summary(EventReader(db).summary()))
        print(f"{result.stops} stop(s)\nevent log: {db}\nsummary: {result.summary_path}")
        return 0

    p.set_defaults(run=run)


#: Every subcommand, in the order `--help` lists them.
COMMANDS: list[Callable] = [_cmd_config, _cmd_eval_trajectories, _cmd_detect, _cmd_model, _cmd_events, _cmd_run,
                            _cmd_replay]


def _cmd_bench(sub) -> None:
    p = sub.add_parser("bench", help="the safety benchmark: scenarios x seeds x policies at simulated time "
                                     "(metrics: docs/bench.md)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per scenario (default 3)")
    p.add_argument("--quick", action="store_true", help="1 seed, 4 scenarios (CI smoke run, under a minute)")
    p.add_argument("--scenarios", default=None, help="comma-separated scenario names (default: the whole suite)")
    p.add_argument("--radii", type=_floats, default=None, help="stop-circle radii to sweep, metres (default 0.6..2.5)")
    p.add_argument("--no-sweep", dest="sweep", action="store_false", help="skip tuning the stop circle")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write bench.json, bench.md (every table) and bench.png here (default: runs/bench-<time>/)")
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")
    p.add_argument("--quiet", action="store_true", help="no per-run progress on stderr")
    p.add_argument("--camera-hz", type=float, default=None, help="camera frame rate (default 15)")

    def run(args) -> int:
        from sim.bench import report, suite

        names = [n.strip() for n in args.scenarios.split(",") if n.strip()] if args.scenarios else None
        progress = (lambda s: None) if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
        try:
            result, written = suite.main(names, args.seeds, args.quick, args.out, args.config, args.radii,
                                         args.sweep, progress, args.camera_hz)
        except ValueError as err:
            print(f"deepspatial: bench: {err}", file=sys.stderr)
            return 2
        print(report.terminal_report(result, written[0].parent))
        return 0

    p.set_defaults(run=run)


COMMANDS.append(_cmd_bench)


def _cmd_demo(sub) -> None:
    p = sub.add_parser("demo", help="the whole service on a simulated robot: rendered RGB-D, real detector, "
                                    "supervisor, event log, REST API and dashboard")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds, paced to the wall clock (60)")
    p.add_argument("--scenario", default="showcase", help="showcase (default) or a bench scenario, e.g. office_loop")
    p.add_argument("--port", type=int, default=None, help="API / dashboard port (default api.port; 0 = a free one)")
    p.add_argument("--fast", action="store_true", help="do not pace to the wall clock")
    p.add_argument("--camera-hz", type=float, default=10.0, help="rendered frames per simulated second (10)")
    p.add_argument("--runs-dir", default="runs", help="each run writes its event log under DIR/demo-<time>-<pid>/")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="YAML file (default: config/default.yaml)")

    def run(args) -> int:
        from perception.detector import DetectorError
        from deepspatial.model_store import open_detector
        from sim.demo import run_demo
        from supervisor.config import load

        try:
            if not (math.isfinite(args.duration) and args.duration > 0):
                raise CliError(f"--duration must be a positive number of seconds, got {args.duration}", 2)
            cfg = load(args.config)
            check_port_free(cfg.api.host, cfg.api.port if args.port is None else args.port)
            # a missing model fails here, before anything starts
            return run_demo(cfg, open_detector(cfg.detector), args.scenario, args.duration, args.port, args.fast, args.runs_dir,
                            args.camera_hz, args.seed)
        except DetectorError as err:
            print(f"deepspatial: demo: {err}", file=sys.stderr)
            return 2
        except (ValueError, RuntimeError, OSError) as err:
            print(f"deepspatial: demo: {err}", file=sys.stderr)
            return 2

    p.set_defaults(run=run)


COMMANDS.append(_cmd_demo)


def _cmd_fleet(sub) -> None:
    from fleet.cli import register

    register(sub)


COMMANDS.append(_cmd_fleet)


def _cmd_sim(sub) -> None:
    p = sub.add_parser("sim", help="one scenario at simulated time under one supervisor: its bench metrics "
                                   "(docs/bench.md) as JSON")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--scenario", default="head_on")
    p.add_argument("--replay", default=None,
                   help="a 'frame ped_id x y' file: replay its farthest walker across the route")
    p.add_argument("--frame-rate", type=float, default=25.0, help="frame rate of the --replay file (Hz)")
    p.add_argument("--lead", type=float, default=0.0, help="--replay: cross this many seconds before the robot")
    p.add_argument("--supervisor", choices=["none", "circle", "stack"], default="stack")
    p.add_argument("--radius", type=float, default=None, help="stop circle radius (m; default: the policy's, 1.0)")
    p.add_argument("--policy", default=None, help="stack: policy kind (default: the config's)")
    p.add_argument("--config", default=None, help="stack: YAML config (default: config/default.yaml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--horizon", type=float, default=5.0, help="largest horizon for the metrics (s)")
    p.add_argument("--log", default=None, help="write the run log (JSON) here")

    def run(args) -> int:
        from sim.bench import single

        if args.list:
            print("\n".join(single.scenario_lines()))
            return 0
        cfg = None
        if args.supervisor == "stack":
            from supervisor.config import load, merge

            cfg = load(args.config)
            if args.policy:
                cfg = merge(cfg, {"policy": {"kind": args.policy}})
        try:
            sc = single.pick_scenario(args.scenario, args.replay, args.frame_rate, args.lead)
            out, log = single.run_single(sc, args.supervisor, args.seed, args.horizon, args.radius, cfg)
        except (ValueError, OSError) as err:
            print(f"deepspatial: sim: {err}", file=sys.stderr)
            return 2
        if args.log:
            log.save(args.log)
        print(json.dumps(out, indent=2))
        return 0

    p.set_defaults(run=run)


COMMANDS.append(_cmd_sim)


#: What the [sim] extra brings (the simulator's sprites, bench figures, detect --save).
SIM_MODULES = ("skimage", "matplotlib")


def build_parser() -> argparse.ArgumentParser:
    from supervisor.version import package_version

    parser = _Parser(
        prog="deepspatial",
        description="DeepSpatial: a collision-predicting cmd_vel supervisor. Run it, review its events, evaluate it.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    parser.add_argument("--debug", action="store_true", help="a failure prints its traceback (default: one line)")
    sub = parser.add_subparsers(dest="command", required=True)
    for register in COMMANDS:
        register(sub)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Exit 0, 2 for bad input (usage, config, files that are not what they should be), 1 for a failure,
    130 on Ctrl-C; every failure is one line on stderr, its traceback only with ``--debug``."""
    from supervisor.config import ConfigError

    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        return 130
    name = f"deepspatial {args.command}"
    try:
        return int(args.run(args) or 0)
    except CliError as err:
        print(f"{name}: {err}", file=sys.stderr)
        return err.code
    except ConfigError as err:
        print(f"{name}: config error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"{name}: interrupted (Ctrl-C); stopped", file=sys.stderr)
        return 130
    except ModuleNotFoundError as err:
        if err.name and err.name.split(".")[0] in SIM_MODULES:   # an install without [sim]
            print(f"{name}: needs {err.name}: pip install 'deepspatial[sim]'", file=sys.stderr)
            return 2
        if args.debug:
            raise
        print(f"{name}: {err} (is the package installed with its extras?)", file=sys.stderr)
        return 1
    except Exception as err:  # noqa: BLE001 - the last line of defence: one line, not a traceback
        if args.debug:
            raise
        text = " ".join(str(err).split()) or "no message"
        print(f"{name}: {type(err).__name__}: {text} (deepspatial --debug {args.command} ... shows the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

"""The fleet's command-line parts: ``deepspatial events ship`` and ``deepspatial fleet serve``.

Registered by deepspatial/cli.py; nothing here imports psycopg until a fleet command runs, so an install
without the ``fleet`` extra keeps every other command (and says what to install for these).
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

FLEET_MODULES = ("psycopg", "psycopg_pool", "obstore")
_NEEDS_EXTRA = "needs the fleet extra: pip install 'deepspatial[fleet]'"


def add_ship_arguments(p: argparse.ArgumentParser) -> None:
    """``events ship``'s options (beside ``events``' own --db, the local log, and --config)."""
    p.add_argument("--to", default=None, metavar="URL", help="ship: the fleet database, postgresql://... "
                                                              "(default fleet.db of the config)")
    p.add_argument("--recordings", default=None, metavar="URL",
                   help="ship: the recordings store, s3://bucket/prefix or file:///dir (default fleet.recordings)")
    p.add_argument("--robot", default=None, help="ship: this robot's name in the fleet (default fleet.robot)")
    p.add_argument("--follow", action="store_true", help="ship: keep shipping as new events close (until SIGTERM)")
    p.add_argument("--batch", type=int, default=None, help="ship: rows per transaction (default fleet.batch_rows)")


def _lacks_fleet_extra(err: ModuleNotFoundError, command: str) -> bool:
    """True (and the one line said) when ``err`` is a module of the ``fleet`` extra that is not installed."""
    if err.name and err.name.split(".")[0] in FLEET_MODULES:
        print(f"deepspatial {command}: {_NEEDS_EXTRA}", file=sys.stderr)
        return True
    return False


def ship(args, cfg) -> int:
    """``deepspatial events ship``: one pass (or ``--follow``); a bad or unreachable URL is one line, exit 2."""
    try:
        from fleet.shipper import Shipper, ShipError
    except ModuleNotFoundError as err:
        if _lacks_fleet_extra(err, "events ship"):
            return 2
        raise
    logging.basicConfig(level=logging.WARNING, format="deepspatial events ship: %(message)s")
    f = cfg.fleet
    db, recordings, robot = args.to or f.db, args.recordings or f.recordings, args.robot or f.robot
    missing = [n for n, v in (("--to", db), ("--recordings", recordings), ("--robot", robot)) if not v]
    if missing:
        print(f"deepspatial events ship: needs {', '.join(missing)} (or fleet.* in the config)", file=sys.stderr)
        return 2
    stop = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: stop.set())
    try:
        shipper = Shipper(db, args.db or cfg.events.path, recordings, robot, batch_rows=args.batch or f.batch_rows,
                          max_recording_mb=f.max_recording_mb, recording_wait_s=f.recording_wait_s).open()
    except ShipError as err:
        print(f"deepspatial events ship: {err}", file=sys.stderr)
        return 2
    try:
        total = shipper.run(follow=args.follow, stop=stop, poll_s=f.poll_s, max_backoff_s=f.max_backoff_s)
    finally:
        shipper.close()
    print(f"robot {robot}: shipped {total.shipped} event(s), {total.present} already there, {total.held} held "
          f"(open, or waiting for their recording), {total.uploaded} recording(s) uploaded")
    return 0


def register(sub) -> None:
    """``deepspatial fleet serve``."""
    p = sub.add_parser("fleet", help="review the whole fleet: serve its events from PostgreSQL and the object store")
    actions = p.add_subparsers(dest="action", required=True)
    serve = actions.add_parser("serve", help="the events API over every robot's shipped events")
    serve.add_argument("--db", required=True, metavar="URL", help="postgresql://... as a read-only role")
    serve.add_argument("--recordings", required=True, metavar="URL", help="s3://bucket/prefix or file:///dir")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8090, help="0 = a free one (printed)")
    serve.add_argument("--token-file", default=None, help="the bearer token (else DEEPSPATIAL_API_TOKEN)")
    serve.add_argument("--cache-dir", default=None, help="where fetched recordings are cached (default: a temp dir)")
    serve.set_defaults(run=_serve)


def _serve(args) -> int:
    try:
        from fleet.app import FleetServeError, create_fleet_app, open_reader
    except ModuleNotFoundError as err:
        if _lacks_fleet_extra(err, "fleet serve"):
            return 2
        raise
    from api.security import resolve_token
    from api.server import ApiServer
    from supervisor.config import ApiSettings

    if not 0 <= args.port <= 65535:
        print(f"deepspatial fleet serve: --port {args.port} is not a port", file=sys.stderr)
        return 2
    token = resolve_token(ApiSettings(token_file=args.token_file))
    try:
        if not token:
            raise FleetServeError("needs an API token (DEEPSPATIAL_API_TOKEN or --token-file)")
        reader = open_reader(args.db, args.recordings, cache_dir=args.cache_dir)
        server = ApiServer(create_fleet_app(reader, token), args.host, args.port).start()
    except (FleetServeError, RuntimeError) as err:
        print(f"deepspatial fleet serve: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: stop.set())
    print(f"deepspatial fleet serve: {server.url}", flush=True)
    try:
        stop.wait()
    finally:
        server.stop()
        reader.pool.close()
    return 0

"""Serve an app over real HTTP on a free port for the API tests (uvicorn through api.server.ApiServer)."""
from __future__ import annotations

import contextlib
import time

import httpx

from api.app import create_app
from api.server import ApiServer
from supervisor.config import ApiSettings


@contextlib.contextmanager
def serve(service, token=None, **settings):
    """Yield an httpx.Client bound to the app served on 127.0.0.1:<free port>; stop the server after."""
    app = create_app(service, ApiSettings(port=0, **settings), token)
    server = ApiServer(app, "127.0.0.1", 0).start()
    try:
        with httpx.Client(base_url=server.url, timeout=10.0) as client:
            client.server = server
            yield client
    finally:
        server.stop()


def wait_for(predicate, timeout_s=5.0, interval_s=0.02, what="condition"):
    """Poll ``predicate`` until it returns a truthy value; fail with ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(interval_s)



@contextlib.contextmanager
def real_service(tmp_path, config=None):
    """The supervisor service over a real SQLite event log in ``tmp_path``.

    Until supervisor.service lands: the in-test fake service over the REAL EventLog.
    """
    from _api_fake import FakeService
    from supervisor.events import EventLog

    log = EventLog(tmp_path / "events.sqlite")
    log.start()
    try:
        yield FakeService(events=log)
    finally:
        log.close()


def seed_events(service, events):
    """Record collision episodes (plain dicts: start_s, horizon_s, track_id, class_name and the Table II
    fields) in the service's real event log through its public ``record``, and wait until written."""
    from supervisor.records import EpisodeClose, EpisodeOpen

    for i, e in enumerate(events):
        key = f"seed-{i}"
        service.events.record(EpisodeOpen(
            key=key, start_s=e["start_s"], horizon_s=e["horizon_s"], track_id=e["track_id"],
            class_name=e["class_name"], alive=e["class_name"] in ("person", "dog"),
            predicted_distance_m=e["predicted_distance_m"], actual_distance_m=e["actual_distance_m"],
            robot_speed_mps=e["robot_speed_mps"], object_speed_mps=e["object_speed_mps"], object_heading_rad=3.1,
            decision="stop", state="stopped", reason="seeded", snapshot={"odom": [], "cmd": []}))
        service.events.record(EpisodeClose(key=key, end_s=e["start_s"] + 0.5))
    assert service.events.flush(10.0), "event log did not flush"

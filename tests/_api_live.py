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

    Until supervisor.service lands this yields the in-test fake (tests/_api_fake.py).
    """
    from _api_fake import FakeService

    yield FakeService()

"""`ApiServer(app, host, port)`: uvicorn in its own daemon thread, beside the control loop.

The control path never waits on it: the server thread only reads the service's snapshots. ``port=0``
binds a free port; ``port`` then reports the one the kernel chose.
"""
from __future__ import annotations

import asyncio
import threading
import time
from typing import Optional

import uvicorn


class ApiServer:
    def __init__(self, app, host: str = "127.0.0.1", port: int = 8080, *, log_level: str = "warning") -> None:
        self.app = app
        self.host = host
        self._requested_port = int(port)
        self._config = uvicorn.Config(
            app, host=host, port=self._requested_port, log_level=log_level, access_log=False,
            lifespan="off", timeout_graceful_shutdown=2, ws="none",
        )
        self._server = uvicorn.Server(self._config)
        self._server.install_signal_handlers = lambda: None  # the service process owns the signals
        self._thread: Optional[threading.Thread] = None
        self._error: Optional[BaseException] = None
        self.restarts = 0  # the same face as api.process.ApiProcess; a thread is not restarted

    @property
    def port(self) -> int:
        """The bound port (the kernel's choice when constructed with port 0)."""
        servers = getattr(self._server, "servers", None) or []
        for server in servers:
            for sock in server.sockets:
                return int(sock.getsockname()[1])
        return self._requested_port

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and self._server.started

    def start(self, timeout_s: float = 10.0) -> "ApiServer":
        """Start serving; returns once the socket is bound (raises if it could not be)."""
        if self._thread is not None:
            raise RuntimeError("ApiServer already started")
        self._thread = threading.Thread(target=self._run, name="api-server", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive():
                raise RuntimeError(f"API server failed to start on {self.host}:{self._requested_port}: {self._error}")
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"API server did not start within {timeout_s} s")
            time.sleep(0.01)
        return self

    def _run(self) -> None:
        try:
            asyncio.run(self._server.serve())
        except BaseException as err:  # reported by start(); the thread must not take the process down
            self._error = err
        if not self._server.started and self._error is None:
            self._error = RuntimeError("uvicorn exited before binding (port in use?)")

    def stop(self, timeout_s: float = 5.0) -> None:
        """End live streams, then ask uvicorn to exit and wait for its thread."""
        stopping = getattr(getattr(self.app, "state", None), "stopping", None)
        if stopping is not None:
            stopping.set()
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self._server.force_exit = True
                self._thread.join(timeout_s)

    def __enter__(self) -> "ApiServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def start_api(service, settings, environ=None):
    """Serve ``service`` as configured (``settings`` = Config.api): None when the API is disabled, an
    api.process.ApiProcess for ``isolation: process`` (the default), an ApiServer thread for ``thread``.

    The token comes from the environment or ``settings.token_file`` (api.security.resolve_token); without
    one the API still serves reads and answers 403 to mutations. Raises ConfigError for an unreadable
    token file and RuntimeError when the port cannot be bound: both are start-up errors.
    """
    import os

    from api.app import create_app
    from api.security import resolve_token

    if not settings.enabled:
        return None
    token = resolve_token(settings, os.environ if environ is None else environ)
    if settings.isolation == "process":
        from api.process import ApiProcess

        return ApiProcess(service, settings, token).start()
    return ApiServer(create_app(service, settings, token), settings.host, settings.port).start()

"""`ApiServer(app, host, port)`: uvicorn in its own daemon thread, beside the control loop; `server_config`:
uvicorn's settings for a server hostile clients share (also the API process's, api/child.py).

The control path never waits on it: the server thread only reads the service's snapshots. ``port=0``
binds a free port; ``port`` then reports the one the kernel chose.
"""
from __future__ import annotations

import asyncio
import threading
import time
from collections import OrderedDict
from typing import Optional

import uvicorn

#: A request's headers must be complete this long after the connection opened (or its previous response
#: ended): a connection that sends nothing, or headers a byte at a time, is closed then.
HEADER_TIMEOUT_S = 10.0
#: An idle kept-alive connection is closed after this (uvicorn's timeout_keep_alive).
KEEP_ALIVE_S = 5
#: Request line + headers, at most (431 past it; h11's max incomplete event size likewise).
MAX_HEADER_BYTES = 64 * 1024
#: Connections held at most; past it the longest-waiting one without a request in flight is closed.
MAX_CONNECTIONS = 4096
#: File descriptors kept for everything else (the SQLite log, recordings, pipes, the listening socket).
FD_RESERVE = 128
#: In-flight requests past the cap before uvicorn answers 503 itself (limit_concurrency = cap + this).
CAP_HEADROOM = 32
BACKLOG = 2048


def raise_open_files_limit() -> int:
    """Raise the soft open-files limit to the hard one; return the soft limit in force. systemd starts a
    service at a soft 1024, which about 1000 idle connections use up: every new one is then refused."""
    try:
        import resource
    except ImportError:  # not POSIX
        return 1024
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = hard if hard != resource.RLIM_INFINITY else 1 << 20  # the kernel refuses an infinite NOFILE
    if soft != resource.RLIM_INFINITY and want > soft:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
            soft = want
        except (ValueError, OSError):
            pass
    return int(soft)


def connection_cap(open_files: int) -> int:
    """Connections held at once under ``open_files`` descriptors, leaving room for the process's own files."""
    return max(16, min(MAX_CONNECTIONS, open_files - FD_RESERVE - CAP_HEADROOM))


def server_config(app, host: str, port: int, *, log_level: str = "warning",
                  header_timeout_s: float = HEADER_TIMEOUT_S) -> uvicorn.Config:
    """uvicorn's config for the API: the open-files limit raised first (the connection cap is sized from it),
    idle and half-open connections bounded in time and number (``_guarded_protocol``), headers in size."""
    cap = connection_cap(raise_open_files_limit())
    config = uvicorn.Config(
        app, host=host, port=port, log_level=log_level, access_log=False, lifespan="off",
        timeout_graceful_shutdown=2, ws="none", http=_guarded_protocol(), backlog=BACKLOG,
        limit_concurrency=cap + CAP_HEADROOM, timeout_keep_alive=KEEP_ALIVE_S,
        h11_max_incomplete_event_size=MAX_HEADER_BYTES,
    )
    config.connection_cap, config.header_timeout_s = cap, float(header_timeout_s)  # read by the protocol
    state = getattr(app, "state", None)
    if state is not None:
        state.connection_cap = cap
    return config


def _guarded_protocol():
    """httptools' protocol plus what uvicorn lacks against a flood of idle connections (h11 without httptools:
    uvicorn's own size limit only)."""
    try:
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    except ImportError:
        return "h11"
    return type("GuardedHttpToolsProtocol", (_Guard, HttpToolsProtocol), {})


class _Guard:
    """Mixed into uvicorn's protocol: a connection waiting for a request's headers (new, or kept alive) must
    complete them within ``header_timeout_s`` and ``MAX_HEADER_BYTES``, and past ``connection_cap`` the
    longest-waiting such connection is closed for the new one, so half-open connections cannot lock a real
    client out. A connection with a request in flight is never closed here."""

    def __init__(self, config, server_state, *args, **kwargs) -> None:
        super().__init__(config, server_state, *args, **kwargs)
        self._cap = getattr(config, "connection_cap", MAX_CONNECTIONS)
        self._header_timeout_s = getattr(config, "header_timeout_s", HEADER_TIMEOUT_S)
        # every connection of this server that waits for headers, oldest first
        self._waiting = server_state.__dict__.setdefault("waiting_for_headers", OrderedDict())
        self._header_timer = None
        self._header_bytes = 0

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._await_headers()
        if len(self.connections) > self._cap and len(self._waiting) > 1:
            oldest = next(iter(self._waiting))  # this one is the newest: never itself
            oldest._drop()

    def _await_headers(self) -> None:
        self._waiting[self] = None
        self._waiting.move_to_end(self)
        self._header_bytes = 0
        if self._header_timer is None:
            self._header_timer = self.loop.call_later(self._header_timeout_s, self._drop)

    def _settle(self) -> None:
        self._waiting.pop(self, None)
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _drop(self) -> None:
        self._settle()
        if self.transport is not None and not self.transport.is_closing():
            self.transport.close()

    def data_received(self, data: bytes) -> None:
        waiting = self in self._waiting
        if waiting:
            self._header_bytes += len(data)
        super().data_received(data)
        if waiting and self in self._waiting and self._header_bytes > MAX_HEADER_BYTES:
            self.transport.write(b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\n"
                                 b"connection: close\r\n\r\n")
            self._drop()

    def on_headers_complete(self) -> None:
        self._settle()
        super().on_headers_complete()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._await_headers()

    def connection_lost(self, exc) -> None:
        self._settle()
        super().connection_lost(exc)


class ApiServer:
    def __init__(self, app, host: str = "127.0.0.1", port: int = 8080, *, log_level: str = "warning",
                 header_timeout_s: float = HEADER_TIMEOUT_S) -> None:
        self.app = app
        self.host = host
        self._requested_port = int(port)
        self._config = server_config(app, host, self._requested_port, log_level=log_level,
                                     header_timeout_s=header_timeout_s)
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
        media = getattr(getattr(self.app, "state", None), "media", None)
        if media is not None:
            media.close()   # its plot process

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

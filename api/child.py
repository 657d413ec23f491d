"""The API process's side of ``api.process.ApiProcess``: serve the REST API from pushed snapshots.

``python -m api.child SNAP_FD CALL_FD`` is started by the parent with two socket pairs: snapshots (status,
scene, config) come down one, mutations (PATCH /config, reset) go up the other and are answered by the
real supervisor. Events are read straight from the SQLite file. The process ends when the parent says stop
or its pipe closes, so it never outlives the supervisor.
"""
from __future__ import annotations

import dataclasses
import math
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any, Optional

from api.pipe import Call, Down, Reply, Up
from perception.codec import encode_scene
from supervisor.config import ApiSettings, Config, ConfigError, ConfigRefused
from supervisor.events.reader import EventReader
from supervisor.process_tuning import freeze_startup_heap, lower_priority
from supervisor.status import UNKNOWN, Status

#: How long the API process waits for the parent to answer a mutation.
CALL_TIMEOUT_S = 5.0


class RemoteSupervisor:
    """api.handle.SupervisorHandle in the API process: snapshots from the parent, mutations sent to it."""

    def __init__(self, calls, events_path: str, recordings_dir=None) -> None:
        self._calls = calls
        self._call_lock = threading.Lock()
        self._lock = threading.Lock()
        self._status: Status = UNKNOWN
        self._scene: tuple = ((), {})
        self._tracks: Optional[list] = []
        self._config: Config = Config()
        self._at: Optional[float] = None
        self.first = threading.Event()
        self.history = EventReader(events_path, recordings_dir=recordings_dir)

    def take(self, msg: dict) -> None:
        """A snapshot from the parent (the reader thread)."""
        with self._lock:
            if msg.get("at") is not None and self._at is not None and msg["at"] < self._at:
                return  # an older snapshot than the one a call's answer brought
            self._status, self._at = msg["status"], msg["at"]
            if "scene" in msg:
                self._scene, self._tracks = msg["scene"], None
            if "config" in msg:
                self._config = msg["config"]
        self.first.set()

    def status(self) -> Status:
        with self._lock:
            status, at = self._status, self._at
        age = math.inf if at is None else max(0.0, time.monotonic() - at)  # inf: no snapshot yet
        return dataclasses.replace(status, snapshot_age_s=age)

    def tracks(self) -> list[dict]:
        with self._lock:  # encoded once per snapshot, on the first request that wants it
            if self._tracks is None:
                self._tracks = encode_scene(*self._scene)
            return self._tracks

    def config(self) -> Config:
        with self._lock:
            return self._config

    def apply_config(self, patch: dict, source: str = "local") -> Config:
        new = self._call(Call.APPLY_CONFIG, (patch, source))
        with self._lock:
            self._config = new
        return new

    def reset(self) -> bool:
        return self._call(Call.RESET, None)

    def _call(self, name: Call, arg: Any):
        with self._call_lock:  # one call in flight: answers come back in order
            self._calls.send((name, arg))
            if not self._calls.poll(CALL_TIMEOUT_S):
                raise RuntimeError(f"supervisor did not answer {name} within {CALL_TIMEOUT_S} s")
            kind, value, snap = self._calls.recv()
        self.take(snap)
        if kind == Reply.CONFIG_REFUSED:
            raise ConfigRefused(value)
        if kind == Reply.CONFIG_ERROR:
            raise ConfigError(value)
        if kind != Reply.OK:
            raise RuntimeError(f"supervisor failed {name}: {value}")
        return value


def _server(snap: Connection, calls: Connection):
    """The uvicorn server for the parent's INIT message: (remote supervisor, app, server, settings)."""
    import uvicorn

    from api.app import create_app
    from api.server import server_config

    kind, init = snap.recv()
    if kind != Down.INIT:
        raise RuntimeError(f"the parent's first message must be {Down.INIT.value!r}, got {kind!r}")
    settings: ApiSettings = init["settings"]
    lower_priority(settings.nice)
    remote = RemoteSupervisor(calls, init["events_path"], init.get("recordings_dir"))
    app = create_app(remote, settings, init["token"])
    server = uvicorn.Server(server_config(app, settings.host, settings.port))  # limits against hostile clients
    server.install_signal_handlers = lambda: None
    return remote, app, server, settings


def _read_snapshots(snap: Connection, remote: RemoteSupervisor, app, server) -> None:
    """Feed the parent's snapshots to ``remote`` until it says stop or goes; then end the server."""
    try:
        while True:
            kind, msg = snap.recv()
            if kind == Down.STOP:
                break
            remote.take(msg)
    except (EOFError, OSError):
        pass  # the parent is gone
    app.state.stopping.set()
    server.should_exit = True


async def _serve(server, snap: Connection) -> None:
    """Run ``server``; once it listens, tell the parent its port."""
    import asyncio

    task = asyncio.create_task(server.serve())
    while not server.started and not task.done():
        await asyncio.sleep(0.01)
    if server.started:
        port = next(s.getsockname()[1] for srv in server.servers for s in srv.sockets)
        snap.send((Up.READY, port))
    await task


def _tell_error(snap: Connection, text: str) -> None:
    try:
        snap.send((Up.ERROR, text))
    except OSError:
        pass


def child_main(argv: list[str]) -> int:
    """The API process (``python -m api.child SNAP_FD CALL_FD``): serve until the parent says stop or goes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent decides
    snap, calls = Connection(int(argv[0])), Connection(int(argv[1]))
    remote, app, server, settings = _server(snap, calls)
    threading.Thread(target=_read_snapshots, args=(snap, remote, app, server), name="api-snapshots",
                     daemon=True).start()
    remote.first.wait(10.0)
    freeze_startup_heap()  # shorter full collections here too (supervisor/process_tuning.py)
    try:
        import uvloop  # uvicorn's own choice when it runs the loop; here we run it, so we choose it
        run = uvloop.run
    except ImportError:
        import asyncio
        run = asyncio.run
    try:
        run(_serve(server, snap))
    except BaseException as err:  # noqa: BLE001 - told to the parent, which reports it as a start error
        _tell_error(snap, f"{type(err).__name__}: {err}")
        return 1
    if not server.started:
        _tell_error(snap, f"uvicorn could not bind {settings.host}:{settings.port} (port in use?)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(child_main(sys.argv[1:]))

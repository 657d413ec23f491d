"""`ApiProcess(service, settings, token)`: the REST API in a child process of its own, fed snapshots.

This is the parent's side; the child's (what it serves, how it calls back) is ``api/child.py``.

Why a process and not a thread: uvicorn, pydantic and JSON encoding run in Python, so an API thread in
the gate's process takes the interpreter lock from the gate. Measured on 2 cores (benchmarks/load.py,
200 req/s): the gate's p99 went from 3.2 ms idle to 64 ms with the API in a thread. In its own process
the HTTP work has its own interpreter, at a lower CPU priority (``api.nice``), and the gate's process
only pays a fixed ``SNAPSHOT_HZ`` copy of its status and tracks, whatever the request rate.

The child reads what it serves:
- status and tracks from the newest snapshot the parent pushed (``snapshot_age_s`` says how old; /ready
  fails when the parent stops pushing),
- events straight from the SQLite file (WAL: readers never block the writer thread),
- the config from the snapshots, and from the answer of its own PATCH.
Mutations (PATCH /config, reset) are calls into the parent over a pipe, answered by the real service,
so validation, atomicity and the config event stay where they are. The child exits when the pipe to
the parent closes (parent stopped or killed), so it never outlives the supervisor.

If the child dies on its own (killed, out of memory, a crash), a watcher thread starts a new one on the
same port after ``RESTART_BACKOFF_S`` (doubling up to ``RESTART_BACKOFF_MAX_S`` while starts keep failing);
``restarts`` counts them. Gating never waits on any of this.
"""
from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Optional

from api.pipe import Call, Down, Reply, Up
from supervisor.config import ApiSettings, Config, ConfigError, ConfigRefused

#: Snapshots pushed to the API process per second: the staleness bound of /status and /tracks.
SNAPSHOT_HZ = 20.0
#: Wait before the first restart of a dead API process; doubled after each failed start, up to the max.
RESTART_BACKOFF_S = 1.0
RESTART_BACKOFF_MAX_S = 30.0
#: How long a restarted child has to come up, as long as the first start has: on a loaded robot its imports
#: alone can take ten seconds, and a deadline shorter than that would kill every try before it answers.
RESTART_TIMEOUT_S = 30.0

log = logging.getLogger(__name__)


class ApiProcess:
    """Serve ``service`` from a spawned child process; the same face as api.server.ApiServer."""

    def __init__(self, service, settings: ApiSettings, token: Optional[str], *,
                 snapshot_hz: float = SNAPSHOT_HZ) -> None:
        self.service = service
        self.settings = settings
        self.host = settings.host
        self._token = token
        self._period_s = 1.0 / float(snapshot_hz)
        self._proc: Optional[subprocess.Popen] = None
        self._snap = self._calls = None
        self._port: Optional[int] = None
        self._stop = threading.Event()
        self._send_lock = threading.Lock()  # the publisher and stop() share the snapshot pipe
        self._threads: list[threading.Thread] = []
        self._watcher: Optional[threading.Thread] = None
        self._sent_config: Optional[Config] = None
        self.restarts = 0  #: children started again after one died on its own

    # ---- the face of ApiServer ---------------------------------------------------------------------------

    @property
    def port(self) -> int:
        return self._port if self._port is not None else self.settings.port

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def pid(self) -> Optional[int]:
        return None if self._proc is None else self._proc.pid

    @property
    def running(self) -> bool:
        return self._proc is not None and self._port is not None and self._proc.poll() is None

    def start(self, timeout_s: float = 30.0) -> "ApiProcess":
        """Start the child and return once it serves (RuntimeError if it cannot bind or start)."""
        if self._proc is not None:
            raise RuntimeError("ApiProcess already started")
        try:
            self._spawn(self.settings.port, timeout_s)
        except RuntimeError:
            self.stop()
            raise
        self._watcher = threading.Thread(target=self._watch, name="api-watcher", daemon=True)
        self._watcher.start()
        return self

    def _spawn(self, port: int, timeout_s: float) -> None:
        """One child: pipes, handshake, then its snapshot and call threads. RuntimeError if it does not serve."""
        snap_parent, snap_child = socket.socketpair()
        call_parent, call_child = socket.socketpair()
        # A fresh interpreter, not fork (DDS threads) nor multiprocessing's spawn (which re-runs the
        # caller's main script): the child imports only the API. Same sys.path, so it finds what we found.
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        fds = (snap_child.fileno(), call_child.fileno())
        proc = subprocess.Popen([sys.executable, "-m", "api.child", *map(str, fds)], pass_fds=fds, env=env,
                                stdin=subprocess.DEVNULL)
        snap_child.close()
        call_child.close()
        snap, calls = Connection(snap_parent.detach()), Connection(call_parent.detach())
        with self._send_lock:
            self._proc, self._snap, self._calls, self._sent_config = proc, snap, calls, None
        settings = self.settings.model_copy(update={"port": port})
        try:
            snap.send((Down.INIT, {"settings": settings, "token": self._token,
                                   "events_path": str(self.service.history.path),
                                   "recordings_dir": getattr(self.service.history, "recordings_dir", None)}))
            self._push()  # the child serves nothing before its first snapshot
            if not snap.poll(timeout_s):
                raise RuntimeError(f"no answer within {timeout_s} s")
            kind, value = snap.recv()
        except (EOFError, OSError, RuntimeError) as err:
            self._end_child()
            raise RuntimeError(f"API process failed to start on {self.host}:{port}: {err}") from None
        if kind != Up.READY:
            self._end_child()
            raise RuntimeError(f"API server failed to start on {self.host}:{port}: {value}")
        self._port = int(value)
        for target, name in ((self._publish, "api-snapshots"), (self._answer, "api-calls")):
            t = threading.Thread(target=target, args=(snap, calls), name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def _watch(self) -> None:
        """Restart the child when it exits without being told to, on the port it had."""
        backoff = RESTART_BACKOFF_S
        while not self._stop.is_set():
            proc = self._proc
            code = proc.wait()
            if self._stop.is_set():
                return
            self._close_pipes()
            log.error("API process %d exited (code %s); restarting it in %.0f s (gating goes on)",
                      proc.pid, code, backoff)
            while not self._stop.wait(backoff):
                try:
                    self._spawn(self.port, RESTART_TIMEOUT_S)
                except RuntimeError as err:
                    if self._stop.is_set():
                        return  # stopped while it was starting: that is why it failed
                    backoff = min(2.0 * backoff, RESTART_BACKOFF_MAX_S)
                    log.error("%s; next try in %.0f s", err, backoff)
                    continue
                self.restarts += 1
                log.warning("API process restarted (pid %d, %s; restart %d)", self._proc.pid, self.url,
                            self.restarts)
                backoff = RESTART_BACKOFF_S
                break

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the child to finish (live streams end first), then make sure it is gone."""
        self._stop.set()
        self._end_child(timeout_s)
        if self._watcher is not None:
            self._watcher.join(timeout_s + RESTART_TIMEOUT_S)
            self._end_child(timeout_s)  # one the watcher was starting as we stopped

    def _end_child(self, timeout_s: float = 5.0) -> None:
        if self._snap is not None and self._send_lock.acquire(timeout=1.0):  # not while a push is stuck
            try:
                self._snap.send((Down.STOP, None))
            except (OSError, ValueError):
                pass
            finally:
                self._send_lock.release()
        if self._proc is not None:
            for end in (None, self._proc.terminate, self._proc.kill):
                if end is not None:
                    end()
                try:
                    self._proc.wait(timeout_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._close_pipes()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout_s)
        self._threads = [t for t in self._threads if t.is_alive()]

    def _close_pipes(self) -> None:
        for conn in (self._snap, self._calls):
            if conn is not None:
                conn.close()

    def __enter__(self) -> "ApiProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- parent side: snapshots out, calls in ------------------------------------------------------------

    def _push(self) -> None:
        cfg = self.service.config()
        # the scene goes as dataclasses (pickled in C, ~0.2 ms for 50 tracks); the child encodes it to JSON
        # form (~4 ms for 50 tracks), so that cost never lands on the gate's interpreter
        msg = {"status": self.service.status(), "scene": self.service.scene(), "at": time.monotonic()}
        with self._send_lock:
            if cfg is not self._sent_config:  # configs are replaced, never mutated: identity says "changed"
                msg["config"] = cfg
                self._sent_config = cfg
            self._snap.send((Down.SNAPSHOT, msg))

    def _publish(self, snap: Connection, calls: Connection) -> None:
        while not self._stop.wait(self._period_s) and snap is self._snap:
            try:
                self._push()
            except (OSError, ValueError, EOFError):  # the child is gone: gating does not care
                return

    def _answer(self, snap: Connection, calls: Connection) -> None:
        while not self._stop.is_set():
            try:
                if not calls.poll(0.2):
                    continue
                name, arg = calls.recv()
            except (OSError, ValueError, EOFError):
                return
            try:
                if name == Call.APPLY_CONFIG:
                    patch, source = arg
                    reply = (Reply.OK, self.service.apply_config(patch, source))
                elif name == Call.RESET:
                    reply = (Reply.OK, bool(self.service.reset()))
                else:
                    reply = (Reply.ERROR, f"unknown call {name!r}")
            except ConfigRefused as err:
                reply = (Reply.CONFIG_REFUSED, str(err))
            except ConfigError as err:
                reply = (Reply.CONFIG_ERROR, str(err))
            except Exception as err:  # noqa: BLE001 - reported to the caller as a 500, never kills the thread
                reply = (Reply.ERROR, f"{type(err).__name__}: {err}")
            try:
                calls.send((*reply, {"status": self.service.status(), "at": time.monotonic()}))
            except (OSError, ValueError):
                return

"""`RecorderProcess`: the episode recorder with its frame work in a child process (``deepspatial run``).

Why: JPEG encoding and CDR serialization (rosbags builds every message in Python) hold the interpreter lock,
so a recorder thread in the gate's process put its writes on the gate's p99. Here a spawned child
(``python -m supervisor.ros.recorder_node``, at ``recording.nice`` and ``recording.idle_priority``)
subscribes every camera's colour topic itself (the gate's process never receives or copies an image), keeps
the frames in its own ring buffer, and encodes and writes each recording, quota included.

The gate's process keeps what it has always kept: the one navigation window (odometry, commands, scenes,
states; the event snapshot reads it too) and the plans (one file per episode, its path in the episode's row).
It sends the child only small things, all from one sender thread, so the control path never writes a pipe:
``OPEN`` when an episode opens (the child holds its frames from ``open - before_s``), and once the clock
passes the recording's end, that window's samples in chunks (each a short pickle) and ``WRITE``; the child
merges them with its frames by stamp, so the file reads as the in-process recorder's did.

A child that dies does not take the gate down: episodes still go to the event log (without a recording,
``recording`` null, while no child runs), ``health()`` says ``process_running: false`` with the exit code,
and a watcher starts a new child after ``RESTART_BACKOFF_S`` (doubling up to ``RESTART_BACKOFF_MAX_S``).
The in-process ``EpisodeRecorder`` stays for the simulator, replay and tests, which run without ROS.
"""
from __future__ import annotations

import enum
import logging
import os
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Callable, Optional

from supervisor.config import RecordingConfig, RosConfig
from supervisor.recording.recorder import EpisodeRecorder
from supervisor.recording.window import NavigationWindow

log = logging.getLogger(__name__)

#: Samples per pickled message to the child: each pickle holds the gate's interpreter lock well under 1 ms.
CHUNK_SAMPLES = 100
RESTART_BACKOFF_S = 1.0
RESTART_BACKOFF_MAX_S = 30.0
#: How long a child has to come up (import rclpy, create its node) before the start counts as failed.
START_TIMEOUT_S = 60.0
#: The child's health comes up the pipe this often.
HEALTH_PERIOD_S = 0.5
#: What the child's health reports (what it does); the rest is the parent's (plans, its queue).
CHILD_KEYS = ("recordings_written", "recordings_evicted", "frames_dropped", "buffer_samples", "buffer_mb",
              "files", "disk_mb", "last_recording", "last_error", "frames_received", "bad_images")


class Down(str, enum.Enum):
    """Parent -> child: ``(INIT, {cfg, dir, ros, cameras})`` first, then these."""

    INIT = "init"
    OPEN = "open"            # (stamp_s, key): plan the recording, hold its frames
    SAMPLES = "samples"      # [Sample]: navigation samples of the next WRITE
    WRITE = "write"          # (opened_s, key, end_s): the samples are all there; write it
    CONFIGURE = "configure"  # RecordingConfig
    STOP = "stop"            # write what is planned, then exit


class Up(str, enum.Enum):
    """Child -> parent."""

    READY = "ready"    # pid
    HEALTH = "health"  # the child's EpisodeRecorder.health() and its own counts
    ERROR = "error"    # text: the start failed


class RecorderProcess(EpisodeRecorder):
    """The service's recorder under ``deepspatial run`` (see the module docstring). ``cameras``: each
    camera's name -> its colour topic; ``ros_args``: what the child's rclpy gets (namespace, remaps)."""

    def __init__(self, cfg: RecordingConfig, directory: str | Path, window: NavigationWindow, *,
                 ros: Optional[RosConfig] = None, clock: Callable[[], float] = time.time,
                 cameras: Optional[dict[str, str]] = None, ros_args: Optional[list[str]] = None) -> None:
        super().__init__(cfg, directory, window, ros=ros, clock=clock, cameras=cameras)
        self._ros = ros or RosConfig()
        self._cameras = cameras or {"front": self._ros.color_topic}
        self.ros_args = list(ros_args or [])
        self._outbox: deque = deque()   # small messages for the sender thread, in order
        self._conn: Optional[Connection] = None
        self._conn_lock = threading.Lock()
        self._proc: Optional[subprocess.Popen] = None
        self._running = False
        self._stop = threading.Event()
        self._watcher: Optional[threading.Thread] = None
        self._child_health: dict = {}
        self._exit_code: Optional[int] = None
        self._counts.update({"recordings_skipped": 0, "send_errors": 0})
        self.restarts = 0  #: children started again after one died

    @property
    def pid(self) -> Optional[int]:
        return None if self._proc is None else self._proc.pid

    @property
    def running(self) -> bool:
        return self._running and self._proc is not None and self._proc.poll() is None

    # ---- lifecycle ---------------------------------------------------------------------------------------

    def start(self) -> None:
        """The folder and the sender thread now; the child on the watcher thread (seconds: rclpy), so the
        gate starts without waiting for it. Until it is up, episodes open without a recording."""
        if self._watcher is not None:
            return
        super().start()
        self._watcher = threading.Thread(target=self._watch, name="recorder-watcher", daemon=True)
        self._watcher.start()

    def wait_running(self, timeout_s: float) -> bool:
        """Wait until a child is up (tests, benchmarks); True if so."""
        deadline = time.monotonic() + timeout_s
        while not self.running:
            if time.monotonic() > deadline or self._stop.is_set():
                return False
            time.sleep(0.05)
        return True

    def close(self, timeout_s: float = 10.0) -> None:
        """Send every planned recording, then tell the child to write them and exit (killed if it does not)."""
        super().close(timeout_s)  # the sender drains the outbox and the queue, then ends
        self._stop.set()
        proc = self._proc
        self._send((Down.STOP, None))
        if proc is not None:
            for end in (None, proc.terminate, proc.kill):
                if end is not None:
                    end()
                try:
                    proc.wait(timeout_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._close_conn()
        if self._watcher is not None:
            self._watcher.join(timeout_s)

    def configure(self, cfg: RecordingConfig) -> None:
        super().configure(cfg)
        self._post((Down.CONFIGURE, cfg))

    # ---- the control path's side ---------------------------------------------------------------------------

    def add_frame(self, stamp_s: float, rgb, camera: str = "front") -> None:
        """Frames reach the child by their topics: nothing to do in the gate's process."""

    def episode_opened(self, stamp_s: float, key: str) -> Optional[str]:
        if not self.running:
            with self._lock:
                self._counts["recordings_skipped"] += 1
            return None  # no child to keep the frames: the episode is logged without a recording
        path = super().episode_opened(stamp_s, key)
        if path is not None:
            self._post((Down.OPEN, (stamp_s, key)))
        return path

    def health(self) -> dict:
        out = super().health()
        child = dict(self._child_health)
        out.update({k: child[k] for k in CHILD_KEYS if k in child})
        out["recordings_dropped"] += child.get("recordings_dropped", 0)
        out["write_errors"] += child.get("write_errors", 0)
        running = self.running
        out["writing"] = running and not self._closed
        # flat, as every health key (/diagnostics shows them as recording_<key>)
        out.update({"process_running": running, "process_pid": self.pid if running else None,
                    "process_restarts": self.restarts, "process_exit_code": self._exit_code})
        if not running and not self._closed:
            out["last_error"] = ("recorder process not running" + (f" (exited with code {self._exit_code})"
                                 if self._exit_code is not None else " yet") + "; episodes are logged without "
                                 "a recording until it is back")
        return out

    # ---- the sender thread (EpisodeRecorder's writer thread, here it writes the pipe) ------------------------

    def _post(self, msg: tuple) -> None:
        with self._cond:
            self._outbox.append(msg)
            self._cond.notify_all()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._outbox and not self._closed:
                    self._cond.wait(0.5)
                if not self._queue and not self._outbox:
                    return
                small = list(self._outbox)
                self._outbox.clear()
                item = self._queue.popleft() if self._queue else None
                self._busy = item is not None
            for msg in small:
                self._send(msg)
            if item is not None:
                plan, samples = item
                nav = [s for s in samples if s.kind != "frame"]
                for i in range(0, len(nav), CHUNK_SAMPLES):
                    self._send((Down.SAMPLES, nav[i:i + CHUNK_SAMPLES]))
                self._send((Down.WRITE, (plan.opened_s, plan.episodes[0], plan.end_s)))
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def _send(self, msg: tuple) -> bool:
        with self._conn_lock:
            conn = self._conn
            if conn is None:
                return False
            try:
                conn.send(msg)
                return True
            except (OSError, ValueError, EOFError):
                pass
        with self._lock:
            self._counts["send_errors"] += 1
        return False

    # ---- the child ---------------------------------------------------------------------------------------

    def _spawn(self) -> None:
        """One child: a socket pair, a fresh interpreter (not fork: DDS threads), INIT, READY. RuntimeError
        when it does not come up."""
        parent_end, child_end = socket.socketpair()
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        fd = child_end.fileno()
        proc = subprocess.Popen([sys.executable, "-m", "supervisor.ros.recorder_node", str(fd)], pass_fds=(fd,),
                                env=env, stdin=subprocess.DEVNULL)
        child_end.close()
        conn = Connection(parent_end.detach())
        self._proc = proc
        try:
            conn.send((Down.INIT, {"cfg": self.cfg, "dir": str(self.dir), "ros": self._ros,
                                   "cameras": self._cameras, "ros_args": self.ros_args}))
            deadline = time.monotonic() + START_TIMEOUT_S
            while not conn.poll(0.2):
                if proc.poll() is not None or time.monotonic() > deadline or self._stop.is_set():
                    raise RuntimeError(f"no answer (exit code {proc.poll()})")
            kind, value = conn.recv()
            if kind != Up.READY:
                raise RuntimeError(str(value))
        except (EOFError, OSError, RuntimeError) as err:
            conn.close()
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            raise RuntimeError(f"recorder process failed to start: {err}") from None
        with self._conn_lock:
            self._conn = conn
        self._running = True
        threading.Thread(target=self._read_health, args=(conn,), name="recorder-health", daemon=True).start()

    def _read_health(self, conn: Connection) -> None:
        while True:
            try:
                kind, value = conn.recv()
            except (EOFError, OSError, ValueError):
                return
            if kind == Up.HEALTH:
                self._child_health = value

    def _close_conn(self) -> None:
        with self._conn_lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def _watch(self) -> None:
        """Start the child, and start it again whenever it exits on its own (gating never waits on this)."""
        backoff = RESTART_BACKOFF_S
        first = True
        while not self._stop.is_set():
            try:
                self._spawn()
            except RuntimeError as err:
                if self._stop.is_set():
                    return
                log.error("%s; next try in %.0f s", err, backoff)
                self._stop.wait(backoff)
                backoff = min(2.0 * backoff, RESTART_BACKOFF_MAX_S)
                continue
            if not first:
                self.restarts += 1
                log.warning("recorder process restarted (pid %d; restart %d)", self._proc.pid, self.restarts)
            first, backoff = False, RESTART_BACKOFF_S
            self._exit_code = code = self._proc.wait()
            self._running = False
            self._close_conn()
            if self._stop.is_set():
                return
            log.error("recorder process %d exited (code %s); restarting it in %.0f s (gating goes on)",
                      self._proc.pid, code, backoff)
            self._stop.wait(backoff)

"""The episode recorder: a ring buffer of what the supervisor saw and did, written as MCAP around each episode.

It reads the service's one window of recent navigation data (supervisor/recording/window.py), which the
service feeds; the recorder adds only frames to it (downscaled by striding, one copy): no encoding, no disk on
the control path. When an episode opens, a recording is planned over
``[open - before_s, open + after_s]``, one file per episode (its path is the episode's ``recording``), so an
engineer opens one file for one stop. When the service's clock passes the end, the window's samples go to a
bounded queue; one writer thread encodes (JPEG, CDR) and writes the file, then enforces the disk quota,
oldest recording first. Episodes of one moment (the 1, 3 and 5 s horizons of one object) share the samples,
and their frames are JPEG-encoded once (a small cache in the writer). A full queue drops the
recording, a full buffer drops the frame: both counted in ``health()`` (/status, /diagnostics), never a wait.
"""
from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from supervisor.config import RecordingConfig, RosConfig
from supervisor.events.reader import recordings_root
from supervisor.private_files import private_dir
from supervisor.recording import messages as m
from supervisor.recording.bagfile import write_mcap
from supervisor.recording.buffer import Sample
from supervisor.recording.window import NavigationWindow

log = logging.getLogger(__name__)

SUFFIX = ".mcap"
JPEG_CACHE = 512  # encoded frames kept by the writer: more than one window holds at the highest frame rate


def recordings_dir(cfg: RecordingConfig, events_path: str | Path) -> Path:
    """Where recordings go: ``cfg.dir``, else ``<event log stem>_recordings`` beside the event log."""
    return recordings_root(events_path, cfg.dir)


@dataclass
class _Plan:
    path: Path
    opened_s: float
    start_s: float
    end_s: float
    episodes: list = field(default_factory=list)


def _topic(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def recording_name(stamp_s: float, key: str) -> str:
    """The file name of the recording of the episode ``key`` opening at ``stamp_s`` (one per episode)."""
    return f"episode-{stamp_s:012.3f}-{key[:12]}{SUFFIX}"


class EpisodeRecorder:
    """See the module docstring. ``clock`` is the service's (simulated time in sim and replay)."""

    def __init__(self, cfg: RecordingConfig, directory: str | Path, window: NavigationWindow, *,
                 ros: Optional[RosConfig] = None, clock: Callable[[], float] = time.time,
                 cameras: Optional[dict[str, str]] = None) -> None:
        """``cameras``: each camera's name -> its colour topic (default: "front" on ``ros.color_topic``)."""
        self.cfg = cfg
        self.dir = Path(directory)
        ros = ros or RosConfig()
        cameras = cameras or {"front": ros.color_topic}
        #: each camera's frame topic in the recording: its colour topic + /compressed, as image_transport names it
        self.frame_topics = {name: _topic(topic) + "/compressed" for name, topic in cameras.items()}
        self.topics = {"frame": next(iter(self.frame_topics.values())), "odom": _topic(ros.odom_topic),
                       "cmd_in": _topic(ros.cmd_in_topic), "cmd_out": _topic(ros.cmd_out_topic),
                       "markers": _topic(ros.markers_topic), "tracks": _topic(ros.tracks_topic),
                       "state": "/deepspatial/state"}
        self.stamped_in, self.stamped_out = ros.cmd_in_stamped, ros.cmd_out_stamped
        self.base_frame_id = ros.base_frame_id
        self.frame_id = ros.odom_frame_id
        self._clock = clock
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._window = window
        window.configure(keep_s=cfg.before_s, max_frame_bytes=int(cfg.buffer_mb * 1024 * 1024))
        self._plans: list[_Plan] = []  # planned recordings whose end the clock has not passed, oldest first
        self._queue: deque = deque()
        self._last_frame_s: dict[str, float] = {}  # per camera
        self._counts = {"recordings_written": 0, "recordings_dropped": 0, "recordings_evicted": 0,
                        "frames_dropped": 0, "write_errors": 0}
        self._bytes = 0
        self._files = 0
        self._last_error: Optional[str] = None
        self._last_path: Optional[str] = None
        self._busy = False
        self._closed = False
        self._thread: Optional[threading.Thread] = None
        self._jpeg_cache: OrderedDict = OrderedDict()  # (id, stamp) of a frame sample -> its CompressedImage

    # ---- lifecycle ----------------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        private_dir(self.dir)
        os.chmod(self.dir, 0o700)  # the recordings' own folder: 0700 even when it was there before
        for stale in self.dir.glob("*" + SUFFIX + ".part"):  # a crash mid-write leaves a part file
            stale.unlink(missing_ok=True)
        self._enforce_quota()
        self._thread = threading.Thread(target=self._run, name="deepspatial-recorder", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 10.0) -> None:
        """Write the recording in progress with what it has, drain the queue, stop the thread."""
        with self._cond:
            if self._closed:
                return
            self._queue_plans_locked(force=True)
            self._closed = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def configure(self, cfg: RecordingConfig) -> None:
        """A live config change: window, rate, size and quota apply from the next sample on."""
        with self._lock:
            self.cfg = cfg
            self._window.configure(keep_s=cfg.before_s, max_frame_bytes=int(cfg.buffer_mb * 1024 * 1024))

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Wait until every queued recording is written (tests, shutdown); True if so."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._queue or self._busy:
                left = deadline - time.monotonic()
                if left <= 0 or self._thread is None or not self._thread.is_alive():
                    return False
                self._cond.wait(left)
            return True

    # ---- the control path's side (cheap, never blocks on the writer) --------------------------------------

    def wants_frame(self, camera: str, stamp_s: float) -> bool:
        """Whether ``add_frame`` would keep a frame of ``camera`` at ``stamp_s`` (convert only those)."""
        with self._lock:
            return camera in self.frame_topics and \
                stamp_s - self._last_frame_s.get(camera, -math.inf) >= 1.0 / self.cfg.frame_hz - 1e-9

    def add_frame(self, stamp_s: float, rgb: np.ndarray, camera: str = "front") -> None:
        """A colour frame (H, W, 3) uint8 of ``camera``; kept at most ``frame_hz`` per camera, downscaled to
        ``frame_width_px``."""
        with self._lock:
            if camera not in self.frame_topics:
                return  # not a camera of this config
            if stamp_s - self._last_frame_s.get(camera, -math.inf) < 1.0 / self.cfg.frame_hz - 1e-9:
                return
            rgb = np.asarray(rgb)
            if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
                return
            k = max(1, math.ceil(rgb.shape[1] / self.cfg.frame_width_px))
            small = np.ascontiguousarray(rgb[::k, ::k])
            self._queue_plans_locked()
            if self._window.add_frame(stamp_s, small, camera):
                self._last_frame_s[camera] = stamp_s
            else:
                self._counts["frames_dropped"] += 1

    def episode_opened(self, stamp_s: float, key: str) -> Optional[str]:
        """Plan (or join) the recording around an episode opening at ``stamp_s``; returns its file path."""
        with self._lock:
            if self._closed:
                return None
            name = recording_name(stamp_s, key)
            p = _Plan(self.dir / name, stamp_s, stamp_s - self.cfg.before_s, stamp_s + self.cfg.after_s, [key])
            self._plans.append(p)
            self._plans.sort(key=lambda plan: plan.end_s)  # (live config may change after_s between episodes)
            self._hold_locked()
            return str(p.path.resolve())

    def has_plan(self, stamp_s: float, key: str) -> bool:
        """Whether the recording of the episode ``key`` opening at ``stamp_s`` is planned and not yet queued."""
        name = recording_name(stamp_s, key)
        with self._lock:
            return any(p.path.name == name for p in self._plans)

    def poll(self) -> None:
        """Hand the planned recording to the writer once the clock has passed its end (also on every add)."""
        with self._lock:
            self._queue_plans_locked()

    def health(self) -> dict:
        samples, frame_bytes = self._window.health()
        with self._lock:
            alive = self._thread is not None and self._thread.is_alive()
            return {"enabled": True, "writing": alive and not self._closed, **self._counts,
                    "queue_depth": len(self._queue), "queue_size": self.cfg.queue_size,
                    "buffer_samples": samples, "buffer_mb": round(frame_bytes / 2**20, 3),
                    "files": self._files, "disk_mb": round(self._bytes / 2**20, 3), "quota_mb": self.cfg.quota_mb,
                    "pending": len(self._plans), "last_recording": self._last_path,
                    "last_error": self._last_error}

    # ---- internals (lock held) ---------------------------------------------------------------------------

    def _hold_locked(self) -> None:
        """The window keeps what the pending recordings still need."""
        self._window.hold_from(min(p.start_s for p in self._plans) if self._plans else None)

    def _queue_plans_locked(self, force: bool = False) -> None:
        now = self._clock()
        while self._plans and (force or now > self._plans[0].end_s):
            p = self._plans.pop(0)
            if len(self._queue) >= self.cfg.queue_size or self._closed:
                self._counts["recordings_dropped"] += 1
                log.warning("recorder: queue full, dropped the recording of %d episode(s)", len(p.episodes))
                continue
            self._queue.append((p, self._window.samples(p.start_s, p.end_s)))
            self._cond.notify_all()
        self._hold_locked()

    # ---- writer thread -----------------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait(0.5)
                if not self._queue:
                    return
                plan, samples = self._queue.popleft()
                self._busy = True
            try:
                samples = sorted(samples, key=lambda s: s.stamp_s)  # (merged from two windows: see process.py)
                size = write_mcap(plan.path, self._messages(samples), self._channel_metadata())
                with self._lock:
                    self._counts["recordings_written"] += 1
                    self._last_path, self._last_error = str(plan.path), None
                log.info("recorder: wrote %s (%d samples, %.1f kB)", plan.path.name, len(samples), size / 1e3)
            except Exception as err:  # noqa: BLE001 - a failed write is counted, the supervisor goes on
                with self._lock:
                    self._counts["write_errors"] += 1
                    self._last_error = f"{type(err).__name__}: {err}"
                log.error("recorder: writing %s failed: %s", plan.path, err)
            self._enforce_quota()
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def _messages(self, samples: list[Sample]):
        tw_in, tw_out = m.twist_type(self.stamped_in), m.twist_type(self.stamped_out)
        for s in samples:
            if s.kind == "frame":
                topic = self.frame_topics.get(s.camera or "front", self.topics["frame"])
                yield topic, "sensor_msgs/msg/CompressedImage", s.stamp_s, self._compressed(s)
            elif s.kind == "odom":
                yield self.topics["odom"], "nav_msgs/msg/Odometry", s.stamp_s, m.odometry(s.value, self.frame_id)
            elif s.kind == "command":
                cin, cout = s.value
                yield self.topics["cmd_in"], tw_in, s.stamp_s, m.twist(s.stamp_s, cin, self.stamped_in,
                                                                      self.base_frame_id)
                yield self.topics["cmd_out"], tw_out, s.stamp_s, m.twist(s.stamp_s, cout, self.stamped_out,
                                                                        self.base_frame_id)
            elif s.kind == "scene":
                tracks, forecasts, robot = s.value
                yield self.topics["markers"], "visualization_msgs/msg/MarkerArray", s.stamp_s, \
                    m.markers(s.stamp_s, tracks, forecasts, self.frame_id)
                yield self.topics["tracks"], "std_msgs/msg/String", s.stamp_s, \
                    m.text(m.scene_json(s.stamp_s, tracks, forecasts, robot, self.frame_id))
            elif s.kind == "state":
                yield self.topics["state"], "std_msgs/msg/String", s.stamp_s, m.text(s.value)

    def _channel_metadata(self) -> dict[str, dict[str, str]]:
        """Each frame topic's camera name, on its MCAP channel (what readers show a frame's camera by)."""
        return {topic: {"camera": name} for name, topic in self.frame_topics.items()}

    def _compressed(self, s: Sample):
        """The frame's CompressedImage, encoded once for all the recordings that hold it (writer thread)."""
        key = (id(s), s.stamp_s)
        msg = self._jpeg_cache.get(key)
        if msg is None:
            msg = self._jpeg_cache[key] = m.compressed_image(s.stamp_s, s.value, self.cfg.jpeg_quality)
            while len(self._jpeg_cache) > JPEG_CACHE:
                self._jpeg_cache.popitem(last=False)
        return msg

    def _enforce_quota(self) -> None:
        """Delete the oldest recordings (by modification time) until all fit in ``quota_mb``."""
        files = []
        for f in self.dir.glob("*" + SUFFIX):
            try:
                files.append((f.stat().st_mtime, f.name, f, f.stat().st_size))
            except FileNotFoundError:
                continue
        files.sort()
        total = sum(size for *_, size in files)
        limit = self.cfg.quota_mb * 1024 * 1024
        evicted = 0
        while files and total > limit:
            *_, f, size = files.pop(0)
            f.unlink(missing_ok=True)
            total -= size
            evicted += 1
        with self._lock:
            self._counts["recordings_evicted"] += evicted
            self._bytes, self._files = total, len(files)

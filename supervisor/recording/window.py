"""The one window of recent navigation data: what both the event snapshot and the episode recording read.

The service feeds it once per input (odometry, the input / output command pair, each perception scene and
state change; the episode recorder adds its downscaled frames). Two readers, one store:

- ``snapshot()``: the paper's "save the navigation data for analysis", the last ``snapshot_s`` seconds of
  odometry and commands as a JSON-ready dict (NaN as None), stored with each stop episode;
- ``samples(start, end)``: the stamped samples an episode recording (supervisor/recording/recorder.py) writes.

Its depth is the longer of the two needs (``snapshot_s``, the recorder's ``before_s``), and a pending
recording holds back the samples it still needs (``hold_from``). Bounded in time, in count and in frame
bytes (supervisor/recording/buffer.py). Thread-safe: its own lock, taken after the recorder's.
"""
from __future__ import annotations

import math
import threading
from typing import Optional, Sequence

from supervisor.recording.buffer import RingBuffer, Sample

#: Samples of one stream a snapshot holds at most (the newest): a fast command source cannot bloat a row.
SNAPSHOT_MAX_SAMPLES = 2000


def _num(v: float) -> Optional[float]:
    return v if math.isfinite(v) else None  # JSON has no NaN


def _odom_row(s: Sample) -> dict:
    t, x, y, yaw, v, w = s.value
    return {"stamp_s": t, "x": _num(x), "y": _num(y), "yaw": _num(yaw), "v_mps": _num(v), "w_radps": _num(w)}


def _command_row(s: Sample) -> dict:
    cmd_in, cmd_out = s.value
    return {"stamp_s": s.stamp_s, "in": [_num(v) for v in cmd_in], "out": [_num(v) for v in cmd_out]}


class NavigationWindow:
    """See the module docstring. ``keep_s``: how far back the recorder needs samples (0: no recorder)."""

    def __init__(self, snapshot_s: float, keep_s: float = 0.0, max_frame_bytes: int = 0,
                 max_samples: int = 200_000) -> None:
        self._buffer = RingBuffer(0.0, max_frame_bytes, max_samples)
        self._lock = threading.Lock()
        self._pin_s: Optional[float] = None
        self._snapshot_s = self._keep_s = 0.0
        self.configure(snapshot_s=snapshot_s, keep_s=keep_s)

    @property
    def snapshot_s(self) -> float:
        return self._snapshot_s

    def configure(self, *, snapshot_s: Optional[float] = None, keep_s: Optional[float] = None,
                  max_frame_bytes: Optional[int] = None) -> None:
        """A live config change (the event snapshot's or the recorder's): applies from the next sample on."""
        if snapshot_s is not None and not (math.isfinite(snapshot_s) and snapshot_s > 0):
            raise ValueError(f"snapshot_s must be a positive number, got {snapshot_s!r}")
        with self._lock:
            self._snapshot_s = float(snapshot_s) if snapshot_s is not None else self._snapshot_s
            self._keep_s = float(keep_s) if keep_s is not None else self._keep_s
            self._buffer.depth_s = max(self._snapshot_s, self._keep_s)
            if max_frame_bytes is not None:
                self._buffer.max_frame_bytes = int(max_frame_bytes)

    # ---- the writers' side ----------------------------------------------------------------------------

    def add_odom(self, values: Sequence[float]) -> None:
        """One odometry sample: (stamp_s, x, y, yaw, v_mps, w_radps)."""
        self._add(Sample(float(values[0]), "odom", tuple(float(v) for v in values)))

    def add_command(self, stamp_s: float, cmd_in: tuple, cmd_out: tuple) -> None:
        """One gated command: the six Twist components in and out."""
        self._add(Sample(float(stamp_s), "command", (cmd_in, cmd_out)))

    def add_scene(self, stamp_s: float, tracks, forecasts, robot) -> None:
        self._add(Sample(float(stamp_s), "scene", (tuple(tracks), tuple(forecasts), robot)))

    def add_state(self, stamp_s: float, body: dict) -> None:
        self._add(Sample(float(stamp_s), "state", dict(body)))

    def add_frame(self, stamp_s: float, rgb, camera: str = "front") -> bool:
        """A (downscaled) colour frame of ``camera``; False when the frame-byte bound refused it."""
        return self._add(Sample(float(stamp_s), "frame", rgb, rgb.nbytes, camera))

    def add_samples(self, samples) -> None:
        """Samples recorded elsewhere (the gate's process, for the recorder process's window)."""
        with self._lock:
            for s in samples:
                self._buffer.add(s, self._pin_s)

    def hold_from(self, pin_s: Optional[float]) -> None:
        """Keep every sample from ``pin_s`` on, however deep (a planned recording needs them); None: release."""
        with self._lock:
            self._pin_s = pin_s

    def _add(self, sample: Sample) -> bool:
        with self._lock:
            return self._buffer.add(sample, self._pin_s)

    # ---- the readers' side ----------------------------------------------------------------------------

    def samples(self, start_s: float, end_s: float) -> list[Sample]:
        """The samples stamped in ``[start_s, end_s]``, in arrival order (what a recording writes)."""
        with self._lock:
            return self._buffer.window(start_s, end_s)

    def snapshot(self, now_s: Optional[float] = None) -> dict:
        """A JSON-ready copy of the last ``snapshot_s`` of odometry and commands, ending at ``now_s``
        (default: each stream's newest sample)."""
        with self._lock:
            window_s = self._snapshot_s
            held = self._buffer.window(-math.inf, math.inf)
        odom = [s for s in held if s.kind == "odom"]
        cmds = [s for s in held if s.kind == "command"]
        return {"window_s": window_s, "odom": [_odom_row(s) for s in _last(odom, window_s, now_s)],
                "commands": [_command_row(s) for s in _last(cmds, window_s, now_s)]}

    def health(self) -> tuple[int, int]:
        """(samples held, frame bytes held)."""
        with self._lock:
            return len(self._buffer), self._buffer.frame_bytes


def _last(stream: list[Sample], window_s: float, now_s: Optional[float]) -> list[Sample]:
    """The samples of one stream in the ``window_s`` ending at ``now_s`` (None: its newest stamp)."""
    if not stream:
        return []
    end = max(s.stamp_s for s in stream) if now_s is None else now_s
    return [s for s in stream if end - window_s <= s.stamp_s <= end][-SNAPSHOT_MAX_SAMPLES:]

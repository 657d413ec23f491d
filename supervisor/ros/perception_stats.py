"""What the perception node reports about itself: rates, drops by reason, latencies, odometry age.

Pure and clock-free (the node passes ``now_s`` from a monotonic clock), shared by the worker thread
that processes frames and the executor thread that publishes ``/diagnostics``, hence one lock. A
dropped frame is always counted under its reason; its log line is rate-limited per kind of problem
(the reason and its detail with the numbers masked, every ``log_period_s``) and says how many of that
kind were not logged since, so a flood of bad frames neither fills the log nor goes unnoticed.
"""
from __future__ import annotations

import re
import threading
from collections import Counter, deque
from dataclasses import dataclass
from typing import Optional


from perception.frame_processor import Drop
from perception.types import Frame, TrackState

OK, WARN, ERROR = 0, 1, 2   # diagnostic_msgs/DiagnosticStatus levels
_NUMBERS = re.compile(r"[-+]?\d[\d.]*")


@dataclass(frozen=True)
class DiagnosticReport:
    """One status: level (OK / WARN / ERROR), a one-line message, key/value pairs (strings)."""

    level: int
    message: str
    values: tuple[tuple[str, str], ...]

    def value(self, key: str) -> Optional[str]:
        return dict(self.values).get(key)


def _quantiles(samples) -> tuple[float, float]:
    """Median and 99th percentile, interpolated as numpy's default does; by sorting the few hundred samples
    in Python (a tenth of np.median + np.percentile's cost, and a report has some fifteen of these)."""
    if not samples:
        return float("nan"), float("nan")
    ordered = sorted(samples)

    def at(q: float) -> float:
        pos = q * (len(ordered) - 1)
        lo = int(pos)
        hi = min(lo + 1, len(ordered) - 1)
        return float(ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo))
    return at(0.5), at(0.99)


class PerceptionStats:
    """Counters and recent samples of one perception node; ``report(now_s)`` -> DiagnosticReport."""

    def __init__(self, odom_timeout_s: float, log_period_s: float = 5.0, rate_window_s: float = 2.0,
                 latency_samples: int = 300, cameras: tuple[str, ...] = ()) -> None:
        """``odom_timeout_s``: odometry older than this is reported stale (the supervisor's own timeout).
        ``cameras``: with more than one, the report also counts each camera's frames
        (``camera.NAME.frames_received|frames_processed|frames_dropped``); one camera: the totals say it."""
        self.odom_timeout_s = float(odom_timeout_s)
        self.log_period_s = float(log_period_s)
        self.rate_window_s = float(rate_window_s)
        self._lock = threading.Lock()
        self.pairs_received = 0
        self.frames_processed = 0
        self.frames_coasted = 0       # processed without the detector (detector.max_rate_hz)
        self.drops: Counter[str] = Counter()
        self.last_drop: Optional[Drop] = None
        self._last_detail: dict[str, str] = {}
        self.odometry_resets = 0
        self.bad_odometry = 0
        self._dropped_since_report = 0
        self._last_log_s: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()
        self._frame_times: deque[float] = deque()
        self._pair_times: deque[float] = deque()
        self._detector_ms: deque[float] = deque(maxlen=latency_samples)
        self._total_ms: deque[float] = deque(maxlen=latency_samples)
        self._latency_ms: deque[float] = deque(maxlen=latency_samples)
        self._latency_samples = latency_samples
        #: every stage the frame and the node timed (``Frame.timings_ms`` + the node's convert / publish)
        self._stage_ms: dict[str, deque[float]] = {}
        self._last_odom_s: Optional[float] = None
        self._tracks = 0
        self._confirmed = 0
        self._cameras = tuple(cameras) if len(cameras) > 1 else ()
        self._per_camera: dict[str, Counter[str]] = {name: Counter() for name in self._cameras}

    # --- recording (any thread) ---------------------------------------------------------------------

    def _count(self, camera: str, what: str, n: int = 1) -> None:
        counter = self._per_camera.get(camera)
        if counter is not None:
            counter[what] += n

    def pair_received(self, now_s: float, camera: str = "") -> None:
        with self._lock:
            self._count(camera, "frames_received")
            self.pairs_received += 1
            self._pair_times.append(now_s)
            self._trim(self._pair_times, now_s)

    def odom_received(self, now_s: float) -> None:
        with self._lock:
            self._last_odom_s = now_s

    def odom_reset(self) -> None:
        with self._lock:
            self.odometry_resets += 1

    def frame_processed(self, now_s: float, frame: Frame, latency_ms: Optional[float] = None,
                        node_stages_ms: Optional[dict[str, float]] = None, camera: str = "") -> None:
        """A frame published; ``latency_ms`` is pair received -> tracks published (queueing included);
        ``node_stages_ms`` the node's own stages around the processor (message conversion, publishing)."""
        with self._lock:
            for name, ms in {**frame.timings_ms, **(node_stages_ms or {})}.items():
                samples = self._stage_ms.get(name)
                if samples is None:
                    samples = self._stage_ms[name] = deque(maxlen=self._latency_samples)
                samples.append(float(ms))
            self.frames_processed += 1
            self._count(camera, "frames_processed")
            self.frames_coasted += not frame.detected
            self._frame_times.append(now_s)
            self._trim(self._frame_times, now_s)
            if "detector" in frame.timings_ms:
                self._detector_ms.append(float(frame.timings_ms["detector"]))
            if "total" in frame.timings_ms:
                self._total_ms.append(float(frame.timings_ms["total"]))
            if latency_ms is not None:
                self._latency_ms.append(float(latency_ms))
            self._tracks = len(frame.tracks)
            self._confirmed = sum(1 for t in frame.tracks if t.state is TrackState.CONFIRMED)

    def dropped(self, now_s: float, drop: Drop, count: int = 1, camera: str = "") -> Optional[str]:
        """Count ``count`` frames (of ``camera``) dropped for ``drop.reason``; the log line to write now, or None."""
        with self._lock:
            self._count(camera, "frames_dropped", count)
            key = drop.reason.value
            self.drops[key] += count
            self._dropped_since_report += count
            self.last_drop = drop
            self._last_detail[key] = drop.detail
            # one log key per kind of problem: a new problem is logged even if its reason was just logged
            return self._log_line(now_s, f"{key}: {_NUMBERS.sub('#', drop.detail)}",
                                  f"dropped {count} frame{'s' if count != 1 else ''}: {drop} "
                                  f"({self.drops[key]} so far for {key})")

    def note(self, now_s: float, key: str, text: str) -> Optional[str]:
        """Any other repeated warning (bad odometry, resets): the rate-limited log line, or None."""
        with self._lock:
            if key == "bad_odometry":
                self.bad_odometry += 1
            return self._log_line(now_s, key, text)

    def _log_line(self, now_s: float, key: str, text: str) -> Optional[str]:
        last = self._last_log_s.get(key)
        if last is not None and now_s - last < self.log_period_s:
            self._suppressed[key] += 1
            return None
        self._last_log_s[key] = now_s
        n, self._suppressed[key] = self._suppressed[key], 0
        return text + (f"; {n} similar not logged in the last {self.log_period_s:g} s" if n else "")

    def _trim(self, times: deque, now_s: float) -> None:
        while times and times[0] < now_s - self.rate_window_s:
            times.popleft()

    # --- reporting (executor thread) ----------------------------------------------------------------

    def odometry_age_s(self, now_s: float) -> Optional[float]:
        with self._lock:
            return None if self._last_odom_s is None else now_s - self._last_odom_s

    def report(self, now_s: float, expecting_frames: bool = True) -> DiagnosticReport:
        """The current status; resets the "dropped since the last report" figure. ``expecting_frames``
        (false for a managed node while inactive): no pair received in the window is a warning."""
        with self._lock:
            self._trim(self._frame_times, now_s)
            self._trim(self._pair_times, now_s)
            rate_hz = len(self._frame_times) / self.rate_window_s
            in_hz = len(self._pair_times) / self.rate_window_s
            det_med, det_p99 = _quantiles(self._detector_ms)
            tot_med, tot_p99 = _quantiles(self._total_ms)
            lat_med, lat_p99 = _quantiles(self._latency_ms)
            odom_age = None if self._last_odom_s is None else now_s - self._last_odom_s
            recent_drops, self._dropped_since_report = self._dropped_since_report, 0
            values = [
                ("frame_rate_hz", f"{rate_hz:.2f}"), ("input_rate_hz", f"{in_hz:.2f}"),
                ("pairs_received", str(self.pairs_received)), ("frames_processed", str(self.frames_processed)),
                ("frames_coasted", str(self.frames_coasted)),
                ("frames_dropped", str(sum(self.drops.values()))),
                *((f"dropped.{k}", str(v)) for k, v in sorted(self.drops.items())),
                *((f"last.{k}", v) for k, v in sorted(self._last_detail.items())),
                ("last_drop", str(self.last_drop) if self.last_drop else ""),
                ("detector_ms_median", f"{det_med:.2f}"), ("detector_ms_p99", f"{det_p99:.2f}"),
                ("frame_to_tracks_ms_median", f"{tot_med:.2f}"), ("frame_to_tracks_ms_p99", f"{tot_p99:.2f}"),
                ("receive_to_publish_ms_median", f"{lat_med:.2f}"), ("receive_to_publish_ms_p99", f"{lat_p99:.2f}"),
                *(item for name, samples in sorted(self._stage_ms.items())
                  for item in zip((f"stage.{name}_ms_median", f"stage.{name}_ms_p99"),
                                  (f"{q:.2f}" for q in _quantiles(samples)))),
                ("odometry_age_s", "none received" if odom_age is None else f"{odom_age:.3f}"),
                ("odometry_resets", str(self.odometry_resets)), ("bad_odometry", str(self.bad_odometry)),
                ("tracks", str(self._tracks)), ("confirmed_tracks", str(self._confirmed)),
                *((f"camera.{name}.{what}", str(self._per_camera[name][what])) for name in self._cameras
                  for what in ("frames_received", "frames_processed", "frames_dropped")),
            ]
            if odom_age is None or odom_age > self.odom_timeout_s:
                level = ERROR
                message = "no odometry received" if odom_age is None else f"odometry silent for {odom_age:.2f} s"
            elif in_hz > 0 and rate_hz == 0:
                level = ERROR
                message = f"frames arriving at {in_hz:.1f} Hz but none processed; last drop: {self.last_drop}"
            elif expecting_frames and in_hz == 0:
                level = WARN
                message = f"no colour/depth pair received in the last {self.rate_window_s:g} s"
            elif recent_drops:
                level = WARN
                message = f"{recent_drops} frames dropped since the last report; last: {self.last_drop}"
            else:
                level, message = OK, f"ok, {rate_hz:.1f} Hz"
            return DiagnosticReport(level, message, tuple(values))

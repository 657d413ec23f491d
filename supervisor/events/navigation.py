"""A ring buffer of the last few seconds of navigation data: the snapshot stored with each stop episode.

The paper's "save the navigation data for analysis": odometry and the input / output commands around a
predicted collision. Bounded in time (``window_s``, trimmed against the newest stamp) and in count
(``max_samples`` per stream), so a fast command source can never grow it without limit. Thread-safe.
"""
from __future__ import annotations

import math
import threading
from collections import deque
from typing import Optional, Sequence


def _num(v: float) -> Optional[float]:
    return v if math.isfinite(v) else None  # JSON has no NaN


class NavigationRecorder:
    """The last ``window_s`` seconds of odometry and of (input, output) command pairs."""

    def __init__(self, window_s: float, max_samples: int = 2000) -> None:
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"window_s must be a positive number, got {window_s!r}")
        self.window_s = float(window_s)
        self._odom: deque = deque(maxlen=max_samples)
        self._cmds: deque = deque(maxlen=max_samples)
        self._lock = threading.Lock()

    def add_odom(self, stamp_s: float, x: float, y: float, yaw: float, v_mps: float, w_radps: float) -> None:
        with self._lock:
            self._odom.append({"stamp_s": stamp_s, "x": _num(x), "y": _num(y), "yaw": _num(yaw),
                               "v_mps": _num(v_mps), "w_radps": _num(w_radps)})
            self._trim(self._odom, stamp_s)

    def add_command(self, stamp_s: float, cmd_in: Sequence[float], cmd_out: Sequence[float]) -> None:
        """One gated command: the six Twist components in and out."""
        with self._lock:
            self._cmds.append({"stamp_s": stamp_s, "in": [_num(v) for v in cmd_in],
                               "out": [_num(v) for v in cmd_out]})
            self._trim(self._cmds, stamp_s)

    def _trim(self, buf: deque, newest_s: float) -> None:
        while buf and buf[0]["stamp_s"] < newest_s - self.window_s:
            buf.popleft()

    def snapshot(self, now_s: Optional[float] = None) -> dict:
        """A JSON-ready copy of the window ending at ``now_s`` (default: the newest sample)."""
        with self._lock:
            odom, cmds = list(self._odom), list(self._cmds)
        if now_s is not None:
            lo = now_s - self.window_s
            odom = [s for s in odom if lo <= s["stamp_s"] <= now_s]
            cmds = [s for s in cmds if lo <= s["stamp_s"] <= now_s]
        return {"window_s": self.window_s, "odom": odom, "commands": cmds}

    def clear(self) -> None:
        with self._lock:
            self._odom.clear()
            self._cmds.clear()

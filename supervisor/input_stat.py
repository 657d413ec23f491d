"""One input stream's freshness: newest trusted stamp, count, smoothed rate, and stamps from the future.

An input's age is ``now - its newest stamp``. A stamp more than ``max_future_s`` ahead of the clock (a sender
whose clock runs ahead: the robot's two computers) is no evidence of freshness: counted as arrived, it
leaves the newest trusted stamp where it was, and ``ahead_s`` says by how much it was ahead until a stamp
within the bound comes. Otherwise such a stream would stay "fresh" for as long as its clock leads after
it stopped. A clock at 0 (simulated time before the first ``/clock``) cannot judge a stamp: until it runs,
stamps are taken as they come (and forgotten when it starts: see ``SupervisorService.clock_went_back``).
"""
from __future__ import annotations

from typing import Optional


class InputStat:
    """Newest stamp, count and a smoothed rate of one input stream."""

    def __init__(self, max_future_s: float = float("inf")) -> None:
        self.max_future_s = max_future_s
        self.last_s: Optional[float] = None
        self.count = 0
        #: how far ahead of the clock the newest untrusted stamp was (None: the newest stamp was trusted)
        self.ahead_s: Optional[float] = None
        self._dt_s: Optional[float] = None

    def seen(self, stamp_s: float, now_s: Optional[float] = None) -> bool:
        """One message stamped ``stamp_s`` arrived at ``now_s``; False when its stamp is too far ahead."""
        self.count += 1
        # a clock at 0 has not started (simulated time before the first /clock): it cannot judge a stamp
        if now_s is not None and now_s > 0.0 and stamp_s - now_s > self.max_future_s:
            self.ahead_s = stamp_s - now_s
            return False
        self.ahead_s = None
        if self.last_s is not None and stamp_s > self.last_s:
            dt = stamp_s - self.last_s
            # exponential average of the interval: dt <- dt + 0.2 (dt_new - dt)
            self._dt_s = dt if self._dt_s is None else self._dt_s + 0.2 * (dt - self._dt_s)
        if self.last_s is None or stamp_s > self.last_s:
            self.last_s = stamp_s
        return True

    def restart(self) -> None:
        """Forget what was seen (the clock went back: those stamps lie in the future now)."""
        self.last_s, self._dt_s, self.ahead_s = None, None, None

    def age_s(self, now_s: float) -> Optional[float]:
        return None if self.last_s is None else max(0.0, now_s - self.last_s)

    def ahead_reason(self, name: str) -> Optional[str]:
        """``"odometry stamped 5.0 s ahead of this clock"`` while the newest stamp was untrusted, else None."""
        if self.ahead_s is None:
            return None
        return f"{name} stamped {self.ahead_s:.1f} s ahead of this clock (more than {self.max_future_s:g} s)"

    def as_dict(self, now_s: float) -> dict:
        return {"age_s": self.age_s(now_s), "rate_hz": (1.0 / self._dt_s) if self._dt_s else None,
                "count": self.count, "ahead_s": self.ahead_s}

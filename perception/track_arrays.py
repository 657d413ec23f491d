"""The array forms the predictors work on: tracks as (n, 2) positions, velocities and accelerations, a
validated vector of times, and the protocol's one-point ``predict`` as the array form for one track."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from perception.types import Track, Vec2


def track_arrays(tracks: Sequence[Track]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, acceleration vectors (n, 2) and position variances tr(P)/2 (n,)."""
    n = len(tracks)
    a = np.empty((n, 6))
    var = np.empty(n)
    for i, t in enumerate(tracks):
        a[i] = (*t.position, *t.velocity, *t.accel)
        var[i] = 0.5 * (t.covariance[0] + t.covariance[3])
    return a[:, 0:2], a[:, 2:4], a[:, 4:6], np.maximum(var, 0.0)


class OnePoint:
    """``predict(track, horizon_s)`` is ``predict_many`` for one track and one time."""

    def predict(self, track: Track, horizon_s: float) -> tuple[Vec2, float]:
        pos, sigma = self.predict_many([track], [horizon_s])
        return (float(pos[0, 0, 0]), float(pos[0, 0, 1])), float(sigma[0, 0])


def as_times(times_s) -> np.ndarray:
    T = np.atleast_1d(np.asarray(times_s, dtype=float))
    if T.ndim != 1 or not np.all(np.isfinite(T)) or np.any(T < 0):
        raise ValueError(f"times must be finite and >= 0 s, got {times_s!r}")
    return T

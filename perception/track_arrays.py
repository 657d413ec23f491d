"""The array forms the predictors work on: tracks as (n, 2) positions, velocities and accelerations, and a
validated vector of times."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from perception.types import Track


def track_arrays(tracks: Sequence[Track]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, acceleration vectors (n, 2) and position variances tr(P)/2 (n,)."""
    n = len(tracks)
    a = np.empty((n, 6))
    var = np.empty(n)
    for i, t in enumerate(tracks):
        a[i] = (*t.position, *t.velocity, *t.accel)
        var[i] = 0.5 * (t.covariance[0] + t.covariance[3])
    return a[:, 0:2], a[:, 2:4], a[:, 4:6], np.maximum(var, 0.0)


def as_times(times_s) -> np.ndarray:
    T = np.atleast_1d(np.asarray(times_s, dtype=float))
    if T.ndim != 1 or not np.all(np.isfinite(T)) or np.any(T < 0):
        raise ValueError(f"times must be finite and >= 0 s, got {times_s!r}")
    return T

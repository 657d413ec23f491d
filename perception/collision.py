"""Collision prediction (SPEC 3.4): robot future pose, per-horizon distance test, closest point of approach.

The papers move the sensor along its linear speed only; we integrate a unicycle with the current (v, w)
exactly (an arc; a straight line when w ~ 0), so a turning robot is handled. A collision at horizon T is a
predicted centre-to-centre distance below the track's threshold (thresholds include the robot radius):
a per-class override, else the alive margin for alive objects, else the default. The closest point of
approach is searched over [0, max horizon] on a fine grid with an exact minimum inside every segment
(relative motion linear between samples), so a crossing between 1 s and 3 s is not missed.
"""
from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np
from pydantic import Field, PrivateAttr, field_validator

from perception.classes import class_key
from perception.horizons import check_horizons
from perception.params import Params
from perception.types import Forecast, Prediction, RobotState, Track, TrackState


class CollisionParams(Params):
    """The ``collision`` section: a predicted centre distance below the threshold is a collision (the
    thresholds include the robot radius); alive classes get ``alive_threshold_m``, listed classes their
    own."""

    threshold_m: float = Field(0.5, gt=0.0, le=20.0)
    class_thresholds_m: dict[str, float] = Field(default_factory=dict)
    alive_threshold_m: float = Field(0.7, gt=0.0, le=20.0)
    cpa_step_s: float = Field(0.1, gt=0.0, le=1.0)  # the grid of the closest-approach search between horizons
    _by_key: dict[str, float] = PrivateAttr(default_factory=dict)

    @field_validator("class_thresholds_m")
    @classmethod
    def _thresholds_positive(cls, v: dict[str, float]) -> dict[str, float]:
        for name, t in v.items():
            if not (math.isfinite(t) and 0 < t <= 20):
                raise ValueError(f"threshold for {name!r} must be in (0, 20] m")
        return v

    def model_post_init(self, context) -> None:
        self._by_key = {class_key(k): float(v) for k, v in self.class_thresholds_m.items()}

    def threshold_for(self, class_name: str, alive: bool) -> float:
        by_key = self._by_key
        t = by_key.get(class_key(class_name)) if by_key else None
        if t is not None:
            return t
        return self.alive_threshold_m if alive else self.threshold_m


def robot_path(robot: RobotState, times_s) -> np.ndarray:
    """Robot positions (k, 2) in odom at ``times_s`` from its pose, unicycle with constant (v, w)."""
    T = np.asarray(times_s, dtype=float)
    v, w, th = robot.v_mps, robot.w_radps, robot.yaw
    if abs(w) < 1e-6:
        # w -> 0: straight line along the heading
        dx, dy = v * T * math.cos(th), v * T * math.sin(th)
    else:
        # exact arc: x = x0 + v/w (sin(th + w T) - sin th),  y = y0 - v/w (cos(th + w T) - cos th)
        r = v / w
        dx = r * (np.sin(th + w * T) - math.sin(th))
        dy = -r * (np.cos(th + w * T) - math.cos(th))
    return np.stack([robot.x + dx, robot.y + dy], axis=-1)


def closest_approach(rel: np.ndarray, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimum of |r(t)| for a relative path (n, k, 2) piecewise linear between ``times_s`` (k,).

    Returns (time of closest approach (n,), distance (n,)).
    """
    n, k = rel.shape[0], rel.shape[1]
    if k == 1:
        return np.full(n, times_s[0]), np.hypot(rel[:, 0, 0], rel[:, 0, 1])
    r0, d = rel[:, :-1, :], np.diff(rel, axis=1)                         # (n, k-1, 2)
    dd = (d * d).sum(axis=2)
    # s* = clip(-(r0 . d) / (d . d), 0, 1): minimiser of |r0 + s d| on the segment
    s = np.clip(-(r0 * d).sum(axis=2) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    closest = r0 + s[..., None] * d
    dist = np.hypot(closest[..., 0], closest[..., 1])                    # (n, k-1)
    j = np.argmin(dist, axis=1)
    rows = np.arange(n)
    t = times_s[j] + s[rows, j] * np.diff(times_s)[j]
    return t, dist[rows, j]


class Forecaster:
    """Tracks + robot state -> one ``Forecast`` per dynamic, non-tentative track."""

    def __init__(self, predictor, horizons_s: Sequence[float], params: CollisionParams, cpa_step_s: float,
                 include_tentative: bool = False, max_robot_lag_s: float = 1.0) -> None:
        """``cpa_step_s``: the grid on which the closest point of approach is searched between horizons."""
        hs = check_horizons(horizons_s)
        self.predictor = predictor
        self.horizons_s = tuple(hs)
        self.params = params
        self.include_tentative = include_tentative
        self.max_robot_lag_s = max_robot_lag_s
        t_max = hs[-1]
        n_steps = max(1, int(math.ceil(t_max / cpa_step_s - 1e-9)))
        grid = np.linspace(0.0, t_max, n_steps + 1)
        self._times = np.unique(np.concatenate([grid, hs]))              # CPA grid with the horizons in it
        self._h_idx = np.searchsorted(self._times, hs)
        # (class, alive) -> threshold, remembered: the params are fixed and a frame asks once per track
        self._threshold_for = functools.lru_cache(maxsize=1024)(params.threshold_for)

    def reset(self) -> None:
        """Forget what the predictor learned (odometry jump, clock going back)."""
        self.predictor.reset()

    def forecast(self, tracks: Sequence[Track], robot: RobotState, stamp_s: float) -> list[Forecast]:
        """Forecasts at ``stamp_s`` (the tracks' frame stamp); the robot is propagated to it from its stamp.

        A robot state more than ``max_robot_lag_s`` away from the frame is an error, never extrapolated.
        """
        lag_s = stamp_s - robot.stamp_s
        if not abs(lag_s) <= self.max_robot_lag_s:
            raise ValueError(f"robot state at {robot.stamp_s} s is {lag_s:.3f} s away from the frame at {stamp_s} s "
                             f"(more than {self.max_robot_lag_s} s)")
        self.predictor.observe(tracks, stamp_s)
        chosen = [t for t in tracks if t.dynamic and (self.include_tentative or t.state is not TrackState.TENTATIVE)]
        if not chosen:
            return []
        T = self._times
        obj, sigma = self.predictor.predict_many(chosen, T, stamp_s)                 # (n, k, 2), (n, k)
        rob = robot_path(robot, T + lag_s)                               # (k, 2)
        rel = obj - rob[None, :, :]
        dist = np.hypot(rel[..., 0], rel[..., 1])                          # (n, k)
        cpa_t, cpa_d = closest_approach(rel, T)
        j = self._h_idx                                                   # plain floats from here on
        at_h, dist_h = obj[:, j, :].tolist(), dist[:, j].tolist()         # (n, na, 2), (n, na)
        sigma_h, rob_h = sigma[:, j].tolist(), [tuple(r) for r in rob[j].tolist()]
        out = []
        for tr, p_i, d_i, s_i, t_i, c_i in zip(chosen, at_h, dist_h, sigma_h, cpa_t.tolist(), cpa_d.tolist()):
            thr = self._threshold_for(tr.class_name, tr.alive)
            preds = tuple(
                Prediction(track_id=tr.id, horizon_s=h, position=tuple(p), sigma_m=s, robot_position=r,
                           distance_m=d, collision=d < thr)
                for h, p, d, s, r in zip(self.horizons_s, p_i, d_i, s_i, rob_h)
            )
            out.append(Forecast(track_id=tr.id, predictions=preds, cpa_time_s=t_i, cpa_distance_m=c_i,
                                cpa_collision=c_i < thr, threshold_m=thr))
        return out

"""The default tracker (SPEC 3.3, ours): a Kalman filter per track in the odom frame, global gated assignment.

Why not the papers' frame-to-frame differencing: raw differences of noisy 3D points make velocity and,
worse, acceleration noise; a greedy match can give one token to two objects. Here every frame is one
global assignment (``scipy.optimize.linear_sum_assignment``) over a cost that is the Mahalanobis distance
of each token to each track's predicted measurement, gated by chi-square, a hard distance cap, class
compatibility and grey-level histogram similarity. Velocity, heading and acceleration are read from the
filter state. Tracks live tentative -> confirmed (``confirm_hits``) -> lost (missed, coasting) -> deleted
(``max_misses`` misses in a row or ``max_coast_s`` without a measurement).

Positions of returned tracks are the filter state at the frame stamp (a coasting track is predicted
forward); ``last_stamp_s`` is the stamp of the last measurement.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Callable, Literal, Optional, Sequence

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from perception.classes import ClassTable
from perception.types import Token, Track, TrackState

IdGenerator = Callable[[], int]

_INFEASIBLE = 1e9


@dataclass(frozen=True)
class KalmanParams:
    """Parameters of the default tracker (mirrors ``supervisor.config.KalmanTrackerConfig``).

    ``motion_model``: ``cv`` = constant velocity, white acceleration noise (``accel_noise_mps2``);
    ``singer`` = constant acceleration decaying with ``accel_damping_s`` (Singer), white jerk noise
    (``jerk_noise_mps3``). ``gate_chi2`` bounds the squared Mahalanobis distance d^2 (2 dof; 13.8 = 99.9 %).
    """

    motion_model: Literal["cv", "singer"] = "cv"
    accel_noise_mps2: float = 2.0
    jerk_noise_mps3: float = 1.0
    accel_damping_s: float = 1.0
    measurement_sigma_m: float = 0.05
    gate_chi2: float = 13.8
    max_gate_m: float = 1.5
    max_hist_diff: int = 60
    hist_cost_weight: float = 1.0
    confirm_hits: int = 3
    max_misses: int = 5
    max_coast_s: float = 1.5
    initial_speed_sigma_mps: float = 1.5
    initial_accel_sigma_mps2: float = 1.0

    def __post_init__(self) -> None:
        if self.motion_model not in ("cv", "singer"):
            raise ValueError(f"motion_model: expected 'cv' or 'singer', got {self.motion_model!r}")
        for name in ("accel_noise_mps2", "jerk_noise_mps3", "accel_damping_s", "measurement_sigma_m",
                     "gate_chi2", "max_gate_m", "max_coast_s", "initial_speed_sigma_mps",
                     "initial_accel_sigma_mps2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {v!r}")
        if self.hist_cost_weight < 0:
            raise ValueError(f"hist_cost_weight: expected >= 0, got {self.hist_cost_weight!r}")
        for name in ("max_hist_diff", "confirm_hits", "max_misses"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < (0 if name == "max_hist_diff" else 1):
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")

    @property
    def dim_x(self) -> int:
        return 4 if self.motion_model == "cv" else 6


class MotionModel:
    """F(dt) and Q(dt) of the chosen model, state [x, y, vx, vy(, ax, ay)]; cached per dt (frames repeat dt)."""

    def __init__(self, params: KalmanParams) -> None:
        self._p = params
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def matrices(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(dt, 6)
        hit = self._cache.get(key)
        if hit is None:
            hit = self._build(key)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = hit
        return hit

    def _build(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        p = self._p
        eye = np.eye(2)
        if p.motion_model == "cv":
            # x_k = F x_{k-1} + w,  F = [[I, dt I], [0, I]],  w ~ N(0, Q) (piecewise white acceleration)
            F = np.block([[eye, dt * eye], [np.zeros((2, 2)), eye]])
            Q = Q_discrete_white_noise(2, dt=dt, var=p.accel_noise_mps2 ** 2, block_size=2, order_by_dim=False)
            return F, Q
        # Singer: a' = -a / tau + jerk noise; exact transition for the damped acceleration
        alpha = 1.0 / p.accel_damping_s
        e = math.exp(-alpha * dt)
        f_pa = (alpha * dt - 1.0 + e) / alpha ** 2
        f_va = (1.0 - e) / alpha
        z = np.zeros((2, 2))
        F = np.block([[eye, dt * eye, f_pa * eye], [z, eye, f_va * eye], [z, z, e * eye]])
        # Q approximated by the white-jerk constant-acceleration block (exact as tau -> inf)
        Q = Q_discrete_white_noise(3, dt=dt, var=p.jerk_noise_mps3 ** 2, block_size=2, order_by_dim=False)
        return F, Q


class _TrackFilter:
    """One track's filter and life-cycle counters (mutable, private to the tracker)."""

    __slots__ = ("id", "class_name", "key", "dynamic", "alive", "kf", "hits", "misses", "state",
                 "first_stamp_s", "last_stamp_s", "hist_peak", "z_m")

    def __init__(self, track_id: int, token: Token, key: str, dynamic: bool, alive: bool,
                 params: KalmanParams, stamp_s: float) -> None:
        n = params.dim_x
        kf = KalmanFilter(dim_x=n, dim_z=2)
        kf.x = np.zeros(n)
        kf.x[:2] = token.position[:2]
        var = [params.measurement_sigma_m ** 2] * 2 + [params.initial_speed_sigma_mps ** 2] * 2
        if n == 6:
            var += [params.initial_accel_sigma_mps2 ** 2] * 2
        kf.P = np.diag(var)
        kf.H = np.eye(2, n)
        kf.R = np.eye(2) * params.measurement_sigma_m ** 2
        self.id = track_id
        self.class_name = token.class_name
        self.key = key
        self.dynamic = dynamic
        self.alive = alive
        self.kf = kf
        self.hits = 1
        self.misses = 0
        self.state = TrackState.CONFIRMED if params.confirm_hits <= 1 else TrackState.TENTATIVE
        self.first_stamp_s = stamp_s
        self.last_stamp_s = stamp_s
        self.hist_peak = int(token.hist_peak)
        self.z_m = _height(token)

    def as_track(self, stamp_s: float) -> Track:
        x, P = self.kf.x, self.kf.P
        accel = (float(x[4]), float(x[5])) if x.shape[0] == 6 else (0.0, 0.0)
        return Track(
            id=self.id, class_name=self.class_name, dynamic=self.dynamic, alive=self.alive, state=self.state,
            position=(float(x[0]), float(x[1])), velocity=(float(x[2]), float(x[3])), accel=accel,
            covariance=(float(P[0, 0]), float(P[0, 1]), float(P[1, 0]), float(P[1, 1])),
            hits=self.hits, misses=self.misses, age_s=stamp_s - self.first_stamp_s,
            last_stamp_s=self.last_stamp_s, hist_peak=self.hist_peak, z_m=self.z_m,
        )


def _height(token: Token) -> float:
    z = float(token.position[2]) if len(token.position) > 2 else 0.0
    return z if math.isfinite(z) else 0.0


def _usable(token: Token) -> bool:
    p = token.position
    return p is not None and math.isfinite(p[0]) and math.isfinite(p[1])


class KalmanTracker:
    """The default ``Tracker``.

    After each update, ``assignment[i]`` is the id of the track that took token i (a new tentative track
    when no live track could), or None when token i had no usable position. The evaluation and the
    property tests read it; the pipeline does not need it.
    """

    def __init__(self, params: KalmanParams = KalmanParams(), classes: Optional[ClassTable] = None,
                 ids: Optional[IdGenerator] = None) -> None:
        self.params = params
        self.classes = classes if classes is not None else ClassTable()
        self._new_id: IdGenerator = ids if ids is not None else itertools.count(1).__next__
        self._model = MotionModel(params)
        self._tracks: list[_TrackFilter] = []
        self._stamp_s: Optional[float] = None
        self.assignment: tuple[Optional[int], ...] = ()

    def reset(self) -> None:
        """Forget every track; ids keep counting so an old id is never reused."""
        self._tracks = []
        self._stamp_s = None
        self.assignment = ()

    def update(self, tokens: Sequence[Token], stamp_s: float) -> list[Track]:
        if not math.isfinite(stamp_s):
            raise ValueError(f"stamp_s must be finite, got {stamp_s!r}")
        if self._stamp_s is not None and stamp_s < self._stamp_s:
            raise ValueError(f"stamp went backwards ({stamp_s} < {self._stamp_s}); call reset() first")
        p = self.params
        dt = 0.0 if self._stamp_s is None else stamp_s - self._stamp_s
        self._stamp_s = stamp_s
        if dt > 0.0:
            F, Q = self._model.matrices(dt)
            for t in self._tracks:
                t.kf.predict(F=F, Q=Q)
        self._tracks = [t for t in self._tracks if stamp_s - t.last_stamp_s <= p.max_coast_s]

        idx = [i for i, tok in enumerate(tokens) if _usable(tok)]
        keys = [self.classes.key(tokens[i].class_name) for i in idx]
        rows, cols = self._associate([tokens[i] for i in idx], keys)

        assigned: list[Optional[int]] = [None] * len(tokens)
        matched_tracks = set()
        for r, c in zip(rows, cols):
            t, tok = self._tracks[r], tokens[idx[c]]
            t.kf.update(np.asarray(tok.position[:2], dtype=float))
            t.hits += 1
            t.misses = 0
            t.last_stamp_s = stamp_s
            t.hist_peak = int(tok.hist_peak)
            t.z_m = _height(tok)
            if t.hits >= p.confirm_hits:
                t.state = TrackState.CONFIRMED
            assigned[idx[c]] = t.id
            matched_tracks.add(r)

        survivors = []
        for r, t in enumerate(self._tracks):
            if r not in matched_tracks:
                t.misses += 1
                if t.state is TrackState.TENTATIVE or t.misses > p.max_misses:
                    continue
                t.state = TrackState.LOST
            survivors.append(t)

        used_cols = set(cols)
        for c, i in enumerate(idx):
            if c in used_cols:
                continue
            tok = tokens[i]
            t = _TrackFilter(self._new_id(), tok, keys[c], self.classes.is_dynamic(tok.class_name),
                             self.classes.is_alive(tok.class_name), p, stamp_s)
            survivors.append(t)
            assigned[i] = t.id
        self._tracks = survivors
        self.assignment = tuple(assigned)
        return [t.as_track(stamp_s) for t in self._tracks]

    def _associate(self, tokens: list[Token], keys: list[str]) -> tuple[list[int], list[int]]:
        """Globally optimal token <-> track pairs inside every gate: (track rows, token columns)."""
        if not self._tracks or not tokens:
            return [], []
        p = self.params
        x = np.array([t.kf.x[:2] for t in self._tracks])                     # (n, 2) predicted H x
        P = np.array([t.kf.P[:2, :2] for t in self._tracks])                 # (n, 2, 2) H P H^T
        z = np.array([tok.position[:2] for tok in tokens], dtype=float)      # (m, 2)
        # y = z - H x  (innovation of every token against every track)
        y = z[None, :, :] - x[:, None, :]                                    # (n, m, 2)
        # S = H P H^T + R
        S = P + self._tracks[0].kf.R
        S_inv = np.linalg.inv(S)
        # d^2 = y^T S^-1 y  (squared Mahalanobis distance)
        d2 = np.einsum("nmi,nij,nmj->nm", y, S_inv, y)
        dist_m = np.sqrt(np.einsum("nmi,nmi->nm", y, y))
        track_keys = np.array([t.key for t in self._tracks], dtype=object)
        same_class = track_keys[:, None] == np.array(keys, dtype=object)[None, :]
        hist_diff = np.abs(np.array([t.hist_peak for t in self._tracks])[:, None]
                           - np.array([tok.hist_peak for tok in tokens])[None, :])
        feasible = (d2 <= p.gate_chi2) & (dist_m <= p.max_gate_m) & same_class & (hist_diff <= p.max_hist_diff)
        if not feasible.any():
            return [], []
        cost = d2 + p.hist_cost_weight * (hist_diff / max(p.max_hist_diff, 1)) ** 2
        cost = np.where(feasible, cost, _INFEASIBLE)
        rows, cols = linear_sum_assignment(cost)
        keep = feasible[rows, cols]
        return rows[keep].tolist(), cols[keep].tolist()


def make_tracker(kind: str, params=None, classes: Optional[ClassTable] = None,
                 ids: Optional[IdGenerator] = None):
    """The tracker registry: ``kalman`` (default, ``KalmanParams``) or ``paper`` (``PaperParams``)."""
    from perception.tracking_paper import PaperParams, PaperTracker

    if kind == "kalman":
        return KalmanTracker(params if params is not None else KalmanParams(), classes, ids)
    if kind == "paper":
        return PaperTracker(params if params is not None else PaperParams(), classes, ids)
    raise ValueError(f"unknown tracker kind {kind!r}; expected one of {TRACKER_KINDS}")


TRACKER_KINDS = ("kalman", "paper")

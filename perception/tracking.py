"""The default tracker (SPEC 3.3, ours): a Kalman filter per track in the odom frame, global gated assignment.

Why not the papers' frame-to-frame differencing: raw differences of noisy 3D points make velocity and,
worse, acceleration noise; a greedy match can give one token to two objects. Here every frame is one
global assignment (``scipy.optimize.linear_sum_assignment``) over a cost that is the Mahalanobis distance
of each token to each track's predicted measurement, gated by chi-square, a hard distance cap, class
compatibility and grey-level histogram similarity. Velocity, heading and acceleration are read from the
filter state. Tracks live tentative -> confirmed (measured over ``confirm_s``) -> lost (missed, coasting) ->
deleted (``max_coast_s`` without a measurement), counted in seconds so that 15 and 30 Hz behave alike.

Manoeuvres: a person can turn on the spot or reverse, which a constant-velocity filter tuned for walking
reads as noise: its gate loses the person after a frame or two and a new track starts without velocity,
exactly when someone turns towards the robot. So each (track, token) pair is also tested under a second
hypothesis, that the velocity changed by ``manoeuvre_speed_mps`` (sigma) at the track's last measurement,
tau ago, or ``manoeuvre_min_s`` ago where that is longer: S_m = S + tau^2 sigma^2 I, a gate in metres that
grows with the elapsed time (3.7 sigma tau: 0.37 m at 15 Hz and at 30 Hz, 0.74 m after a missed 15 Hz frame).
Why the floor: a velocity change shows in the position only as tau times the change, so at 30 Hz one frame
after a reversal the person is 0.09 m off the constant-velocity prediction, within noise; the filter then
explains the turn as noise for several frames, lags, and two walkers near each other swap (tracker_quality
at 30 Hz, 50 people, 8 seeds: 23 identity switches on instant turns without the floor, 6 with it, norfair 12).
A pair's cost is the lower negative log-likelihood of the two (d^2 +
ln det S, plus ``manoeuvre_cost`` for the manoeuvre), so a pair the constant-velocity filter explains costs
exactly d^2, as before. A pair matched as a manoeuvre is updated with P inflated by that velocity change
(``_manoeuvre``), so this one update re-learns the velocity instead of the filter's slow drift.

Positions of returned tracks are the filter state at the frame stamp (a coasting track is predicted
forward); ``last_stamp_s`` is the stamp of the last measurement.

Measurement noise (``measurement_model``): ``fixed`` (default) is R = measurement_sigma_m^2 I for every
token; ``stereo`` takes R from the token's camera depth z like a stereo depth camera (RealSense D435):
sigma = depth_sigma_base_m + max(depth_sigma_k_per_m z^2, bearing_sigma_rad z), isotropic (the larger
of the along-axis and across-axis terms: a bound, as the tracker does not know the camera's heading);
a token without a camera point (replayed annotations) gets ``measurement_sigma_m``. Measured in the
simulator, ``stereo`` is the honest R but makes head-on reactions 0.1-0.5 s slower (at 5-6 m its larger
R needs more frames before a walker's velocity counts) and the velocity noisier near the robot, so it
is not the default.

Still or moving: with ``accel_noise_mps2`` sized for walking people, the filter's velocity follows the
measurement noise, and a still chair reads 0.1-0.3 m/s -- enough for a 5 s prediction to put it in
the robot's path. So each track also carries C, the covariance its estimate error would have if the
object were still (the filter's own gains and R, no process noise: C = (I - KH) F C F^T (I - KH)^T +
K R K^T, from C = diag(R, 0) at birth, when the zero initial velocity is exact for a still object).
Under that hypothesis the velocity estimate v is N(0, C_v), so d^2 = v^T C_v^-1 v is chi-square with
2 dof. A still track turns ``moving`` when d^2 > ``motion_chi2`` (5.99: 5 % false alarms per frame)
and stays moving while d^2 > ``motion_hold_chi2`` (hysteresis: a slow walker near the threshold does
not flicker); below ``motion_min_speed_mps`` a track is always still. The test is against camera noise:
under ``motion_test: camera`` (default) it runs on tracks whose last token came with a camera point;
replayed annotations (SPEC 9.1: near noise-free, 2.5 Hz, where R = measurement_sigma_m would make the
filter's velocity noise 0.18 m/s and every walker slower than ~0.45 m/s read still) keep the filter
velocity; ``all`` tests them too. A still track is reported with
zero velocity and acceleration (the raw filter velocity stays in ``Track.filter_velocity``) and the
predictors keep it where it is; the filter itself is untouched.
"""
from __future__ import annotations

import itertools
import math
from typing import Callable, Literal, Optional, Sequence

import numpy as np
from pydantic import Field

from perception.classes import ClassTable
from perception.params import Params, make_kind
from perception.tracking_paper import PaperParams, PaperTracker
from perception.types import Token, Track, TrackState

IdGenerator = Callable[[], int]

_INFEASIBLE = 1e9
_EYE2 = np.eye(2)   # read-only: R = r I of a 2-D measurement

# A note on imports: filterpy and scipy.optimize are imported when a tracker is built, not here. The
# config model (and so the API process, the CLI and every node at start) imports this module for
# ``KalmanParams``; filterpy brings scipy.stats and matplotlib with it, which tripled the API process's
# start-up on a busy 2-core machine (7.6 -> 26 s) and its memory (36 -> 117 MB).


class KalmanParams(Params):
    """Parameters of the default tracker (the config's ``tracker.kalman``).

    ``motion_model``: ``cv`` = constant velocity, white acceleration noise (``accel_noise_mps2``; measured
    best on UCY); ``singer`` = constant acceleration decaying with ``accel_damping_s`` (Singer), white jerk
    noise (``jerk_noise_mps3``). ``gate_chi2`` bounds the squared Mahalanobis distance d^2 (2 dof; 13.8 =
    99.9 %). ``measurement_model`` stereo: R from each token's camera depth z, sigma = depth_sigma_base_m +
    max(depth_sigma_k_per_m z^2, bearing_sigma_rad z) (a D435-like stereo camera); fixed, and tokens without
    a camera point: ``measurement_sigma_m``. A track is reported moving only when its velocity is significant
    against what noise makes a still object read (d^2 > ``motion_chi2``, 2 dof; it stays moving while d^2 >
    ``motion_hold_chi2``) and its speed is >= ``motion_min_speed_mps``; else velocity 0 (0 turns a test
    off). ``motion_test`` camera: only tracks fed by camera tokens (with a depth point) are tested; all:
    replayed annotations too. ``manoeuvre_speed_mps``: sigma of the velocity change a person may make between
    two measurements (a second gate and update hypothesis, module docstring; 0 = off), ``manoeuvre_cost``
    what choosing it costs in d^2 units, ``manoeuvre_min_s`` how far back at least the change may have
    happened (a 15 Hz frame; module docstring). Life cycle in seconds, so a 15 and a 30 Hz camera behave alike: a
    track is confirmed once it has been measured (at least twice) over ``confirm_s``, and deleted
    ``max_coast_s`` after its last measurement (a tentative one at its first miss).
    """

    motion_model: Literal["cv", "singer"] = "cv"
    accel_noise_mps2: float = Field(2.0, gt=0.0, le=100.0)
    jerk_noise_mps3: float = Field(1.0, gt=0.0, le=1000.0)
    accel_damping_s: float = Field(1.0, gt=0.0, le=100.0)
    measurement_sigma_m: float = Field(0.05, gt=0.0, le=5.0)
    measurement_model: Literal["fixed", "stereo"] = "fixed"
    depth_sigma_base_m: float = Field(0.01, gt=0.0, le=5.0)
    depth_sigma_k_per_m: float = Field(0.0025, ge=0.0, le=1.0)
    bearing_sigma_rad: float = Field(0.006, ge=0.0, le=1.0)
    motion_chi2: float = Field(5.99, ge=0.0, le=1000.0)
    motion_hold_chi2: float = Field(2.0, ge=0.0, le=1000.0)
    motion_min_speed_mps: float = Field(0.1, ge=0.0, le=10.0)
    motion_test: Literal["camera", "all"] = "camera"
    gate_chi2: float = Field(13.8, gt=0.0, le=1000.0)
    max_gate_m: float = Field(1.5, gt=0.0, le=20.0)
    max_hist_diff: int = Field(60, ge=0, le=255)
    hist_cost_weight: float = Field(1.0, ge=0.0, le=100.0)
    manoeuvre_speed_mps: float = Field(1.5, ge=0.0, le=20.0)
    manoeuvre_cost: float = Field(4.0, ge=0.0, le=1000.0)
    manoeuvre_min_s: float = Field(0.066, ge=0.0, le=1.0)
    confirm_s: float = Field(0.1, ge=0.0, le=10.0)
    max_coast_s: float = Field(0.5, gt=0.0, le=60.0)
    initial_speed_sigma_mps: float = Field(1.5, gt=0.0, le=50.0)
    initial_accel_sigma_mps2: float = Field(1.0, gt=0.0, le=50.0)

    @property
    def dim_x(self) -> int:
        return 4 if self.motion_model == "cv" else 6

    def measurement_var(self, token: Token) -> float:
        """sigma^2 of R = sigma^2 I for one token: the stereo model at its camera depth, else the fixed sigma."""
        pc = token.position_cam
        if self.measurement_model == "stereo" and pc is not None and len(pc) > 2 and math.isfinite(pc[2]) \
                and pc[2] > 0:
            z = float(pc[2])
            sigma = self.depth_sigma_base_m + max(self.depth_sigma_k_per_m * z * z, self.bearing_sigma_rad * z)
            return sigma * sigma
        return self.measurement_sigma_m ** 2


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
        from filterpy.common import Q_discrete_white_noise  # lazily: see the note on imports above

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


class _TrackRecord:
    """One track's identity and life-cycle counters (mutable, private to the tracker). Its filter state is
    row ``i`` of the tracker's stacked arrays, where ``i`` is its place in the tracker's list."""

    __slots__ = ("id", "class_name", "key", "dynamic", "alive", "hits", "misses", "state",
                 "first_stamp_s", "last_stamp_s", "hist_peak", "z_m", "moving", "sensed", "measured")

    def __init__(self, track_id: int, token: Token, key: str, dynamic: bool, alive: bool,
                 params: KalmanParams, stamp_s: float) -> None:
        self.moving = False
        self.id = track_id
        self.class_name = token.class_name
        self.key = key
        self.dynamic = dynamic
        self.alive = alive
        self.hits = 0
        self.state = TrackState.TENTATIVE
        self.first_stamp_s = stamp_s
        self.take(token, stamp_s, params.confirm_s)

    def take(self, token: Token, stamp_s: float, confirm_s: float) -> None:
        """Count the token this track was measured by (its birth token too) and keep what it tells."""
        self.sensed = token.position_cam is not None
        self.measured = (float(token.position[0]), float(token.position[1]))
        self.hits += 1
        self.misses = 0
        self.last_stamp_s = stamp_s
        self.hist_peak = int(token.hist_peak)
        self.z_m = _height(token)
        if self.hits >= 2 and stamp_s - self.first_stamp_s >= confirm_s - 1e-6:
            self.state = TrackState.CONFIRMED

    def judge_motion(self, params: KalmanParams, speed: float, det: float, d2: float) -> None:
        """Moving iff v^T C_v^-1 v > motion_chi2 and |v| >= motion_min_speed_mps (module docstring)."""
        if not self.sensed and params.motion_test == "camera":
            self.moving = True
        elif speed < params.motion_min_speed_mps:
            self.moving = False
        elif params.motion_chi2 <= 0.0:
            self.moving = True
        elif det <= 1e-18:                  # a C_v of ~0 (no update yet) makes any v significant
            self.moving = speed > 0.0
        else:                               # hysteresis: a moving track stays moving above the hold level
            self.moving = bool(d2 > (min(params.motion_hold_chi2, params.motion_chi2) if self.moving
                                     else params.motion_chi2))

    def as_track(self, stamp_s: float, x: list, P: list) -> Track:
        raw_v = (x[2], x[3])
        if self.moving:
            velocity = raw_v
            accel = (x[4], x[5]) if len(x) == 6 else (0.0, 0.0)
        else:
            velocity = accel = (0.0, 0.0)
        return Track(
            id=self.id, class_name=self.class_name, dynamic=self.dynamic, alive=self.alive, state=self.state,
            position=(x[0], x[1]), velocity=velocity, accel=accel,
            covariance=(P[0][0], P[0][1], P[1][0], P[1][1]),
            hits=self.hits, misses=self.misses, age_s=stamp_s - self.first_stamp_s,
            last_stamp_s=self.last_stamp_s, hist_peak=self.hist_peak, z_m=self.z_m,
            moving=self.moving, filter_velocity=raw_v, measured=self.measured,
        )


def _height(token: Token) -> float:
    z = float(token.position[2]) if len(token.position) > 2 else 0.0
    return z if math.isfinite(z) else 0.0


def _usable(token: Token) -> bool:
    p = token.position
    return p is not None and math.isfinite(p[0]) and math.isfinite(p[1])


class KalmanTracker:
    """The default ``Tracker``.

    The filters of all tracks run as one: state x (n, d), covariance P (n, d, d) and the still-object
    covariance C (n, d, d) are stacked, so a frame's predict and update are a few array products whatever
    the number of tracks. The equations are filterpy's ``KalmanFilter`` (Joseph form; F and Q from
    ``filterpy.common``), which the tests hold this to; one filterpy object per track cost half of the
    tokens -> decision budget at 10 tracks in Python call overhead.

    After each update, ``assignment[i]`` is the id of the track that took token i (a new tentative track
    when no live track could), or None when token i had no usable position. The evaluation and the
    property tests read it; the pipeline does not need it.
    """

    def __init__(self, params: KalmanParams = KalmanParams(), classes: Optional[ClassTable] = None,
                 ids: Optional[IdGenerator] = None) -> None:
        # the filter's libraries load now, while the tracker is built at start-up, never in a frame's time
        import filterpy.common  # noqa: F401
        import scipy.optimize  # noqa: F401

        self.params = params
        self.classes = classes if classes is not None else ClassTable()
        self._new_id: IdGenerator = ids if ids is not None else itertools.count(1).__next__
        self._model = MotionModel(params)
        self._eye = np.eye(params.dim_x)
        self.reset()

    def reset(self) -> None:
        """Forget every track; ids keep counting so an old id is never reused."""
        d = self.params.dim_x
        self._tracks: list[_TrackRecord] = []
        self._x = np.zeros((0, d))
        self._P = np.zeros((0, d, d))
        self._C = np.zeros((0, d, d))
        self._stamp_s: Optional[float] = None
        self.assignment: tuple[Optional[int], ...] = ()

    def update(self, tokens: Sequence[Token], stamp_s: float,
               visible: Optional[Callable[[float, float], bool]] = None) -> list[Track]:
        """Tracks at ``stamp_s`` after measuring ``tokens``. ``visible(x, y)``: could the camera that took
        the tokens see that odom point? A track it could not see (behind it, another camera's) is predicted
        but not missed: no camera looked for it (only ``max_coast_s`` without a measurement forgets it).
        None: every track was looked for (one camera)."""
        if not math.isfinite(stamp_s):
            raise ValueError(f"stamp_s must be finite, got {stamp_s!r}")
        if self._stamp_s is not None and stamp_s < self._stamp_s:
            raise ValueError(f"stamp went backwards ({stamp_s} < {self._stamp_s}); call reset() first")
        p = self.params
        dt = 0.0 if self._stamp_s is None else stamp_s - self._stamp_s
        self._stamp_s = stamp_s
        if dt > 0.0 and self._tracks:
            self._predict(*self._model.matrices(dt))
        live = [r for r, t in enumerate(self._tracks) if stamp_s - t.last_stamp_s <= p.max_coast_s]
        if len(live) < len(self._tracks):
            self._keep(live)

        idx = [i for i, tok in enumerate(tokens) if _usable(tok)]
        keys = [self.classes.key(tokens[i].class_name) for i in idx]
        r_var = np.array([p.measurement_var(tokens[i]) for i in idx])
        z = np.array([tokens[i].position[:2] for i in idx], dtype=float).reshape(-1, 2)
        rows, cols, manoeuvred = self._associate([tokens[i] for i in idx], keys, z, r_var, stamp_s)
        if manoeuvred:
            self._manoeuvre(manoeuvred, stamp_s)
        if rows:
            self._correct(rows, z[cols], r_var[cols])

        assigned: list[Optional[int]] = [None] * len(tokens)
        for r, c in zip(rows, cols):
            t = self._tracks[r]
            t.take(tokens[idx[c]], stamp_s, p.confirm_s)
            assigned[idx[c]] = t.id

        matched = set(rows)
        survivors = []
        for r, t in enumerate(self._tracks):
            if r not in matched and (visible is None or visible(float(self._x[r, 0]), float(self._x[r, 1]))):
                t.misses += 1
                if t.state is TrackState.TENTATIVE:
                    continue
                t.state = TrackState.LOST
            survivors.append(r)
        if len(survivors) < len(self._tracks):
            self._keep(survivors)

        used_cols = set(cols)
        born = [c for c in range(len(idx)) if c not in used_cols]
        for c in born:
            tok = tokens[idx[c]]
            t = _TrackRecord(self._new_id(), tok, keys[c], self.classes.is_dynamic(tok.class_name),
                             self.classes.is_alive(tok.class_name), p, stamp_s)
            self._tracks.append(t)
            assigned[idx[c]] = t.id
        if born:
            self._birth(z[born], r_var[born])
        self.assignment = tuple(assigned)
        return self._report(stamp_s)

    def _predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        """x = F x, P = F P F^T + Q for every track; C = F C F^T (a still object has no process noise)."""
        self._x = self._x @ F.T
        self._P = F @ self._P @ F.T + Q
        self._C = F @ self._C @ F.T

    def _correct(self, rows: list[int], z: np.ndarray, r_var: np.ndarray) -> None:
        """The measurement update of the matched tracks, R = r I per token, H = [I 0] (filterpy's equations:
        K = P H^T S^-1, x += K y, P = (I - KH) P (I - KH)^T + K R K^T), and the same step for C."""
        x, P, C = self._x[rows], self._P[rows], self._C[rows]
        S = P[:, :2, :2] + r_var[:, None, None] * _EYE2
        K = P[:, :, :2] @ np.linalg.inv(S)                                   # (k, d, 2)
        self._x[rows] = x + (K @ (z - x[:, :2])[:, :, None])[:, :, 0]
        A = np.broadcast_to(self._eye, P.shape).copy()                       # I - K H, H = [I 0]
        A[:, :, :2] -= K
        At = A.transpose(0, 2, 1)
        KRK = r_var[:, None, None] * (K @ K.transpose(0, 2, 1))
        self._P[rows] = A @ P @ At + KRK
        self._C[rows] = A @ C @ At + KRK

    def _birth(self, z: np.ndarray, r_var: np.ndarray) -> None:
        """New tracks at their tokens: zero velocity (and acceleration); C = diag(R, 0), exact if still."""
        p, k, d = self.params, len(z), self.params.dim_x
        x = np.zeros((k, d))
        x[:, :2] = z
        var = np.empty((k, d))
        var[:, :2] = r_var[:, None]
        var[:, 2:4] = p.initial_speed_sigma_mps ** 2
        var[:, 4:] = p.initial_accel_sigma_mps2 ** 2
        C = np.zeros((k, d, d))
        C[:, 0, 0] = C[:, 1, 1] = r_var
        self._x = np.concatenate([self._x, x])
        self._P = np.concatenate([self._P, var[:, :, None] * self._eye])
        self._C = np.concatenate([self._C, C])

    def _keep(self, rows: list[int]) -> None:
        self._tracks = [self._tracks[r] for r in rows]
        self._x, self._P, self._C = self._x[rows], self._P[rows], self._C[rows]

    def _report(self, stamp_s: float) -> list[Track]:
        """Judge every track still or moving (module docstring) and return them as ``Track``s."""
        if not self._tracks:
            return []
        v0, v1 = self._x[:, 2], self._x[:, 3]
        a, b, c = self._C[:, 2, 2], self._C[:, 2, 3], self._C[:, 3, 3]
        det = a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            d2 = (c * v0 * v0 - 2.0 * b * v0 * v1 + a * v1 * v1) / det
        p = self.params
        xs, Ps = self._x.tolist(), self._P[:, :2, :2].tolist()
        out = []
        for t, x, P, speed, det_i, d2_i in zip(self._tracks, xs, Ps, np.hypot(v0, v1).tolist(), det.tolist(),
                                               d2.tolist()):
            t.judge_motion(p, speed, det_i, d2_i)
            out.append(t.as_track(stamp_s, x, P))
        return out

    def _manoeuvre_tau(self, stamp_s: float) -> np.ndarray:
        """tau per track: how long ago its velocity may have changed, since its last measurement and at least
        ``manoeuvre_min_s`` (module docstring)."""
        return np.maximum(stamp_s - np.array([t.last_stamp_s for t in self._tracks]), self.params.manoeuvre_min_s)

    def _manoeuvre_var(self, stamp_s: float) -> np.ndarray:
        """tau^2 sigma_m^2 per track: the position variance a velocity change of sigma_m tau ago adds to the
        prediction."""
        return (self._manoeuvre_tau(stamp_s) * self.params.manoeuvre_speed_mps) ** 2

    def _manoeuvre(self, rows: list[int], stamp_s: float) -> None:
        """P += sigma_m^2 [[tau^2 I, tau I], [tau I, I]] for the tracks a manoeuvre explained: their velocity
        may have changed by sigma_m tau ago, so this update re-learns it."""
        sigma2 = self.params.manoeuvre_speed_mps ** 2
        taus = self._manoeuvre_tau(stamp_s).tolist()
        for r in rows:
            tau = taus[r]
            J = np.zeros((self.params.dim_x,) * 2)
            J[:2, :2] = tau * tau * _EYE2
            J[:2, 2:4] = J[2:4, :2] = tau * _EYE2
            J[2:4, 2:4] = _EYE2
            self._P[r] += sigma2 * J

    def _associate(self, tokens: list[Token], keys: list[str], z: np.ndarray, r_var: np.ndarray,
                   stamp_s: float) -> tuple[list[int], list[int], list[int]]:
        """Globally optimal token <-> track pairs inside every gate: (track rows, token columns, the rows of
        those pairs that a manoeuvre explained, module docstring)."""
        if not self._tracks or not tokens:
            return [], [], []
        p = self.params
        x = self._x[:, :2]                                                   # (n, 2) predicted H x
        P = self._P[:, :2, :2]                                               # (n, 2, 2) H P H^T
        # y = z - H x  (innovation of every token against every track)
        y = z[None, :, :] - x[:, None, :]                                    # (n, m, 2)
        y0, y1 = y[..., 0], y[..., 1]
        # S = H P H^T + R, R = r I per token: S = [[a, b], [b, c]] per (track, token)
        a = P[:, 0, 0][:, None] + r_var[None, :]
        b = P[:, 0, 1][:, None] + np.zeros_like(r_var)[None, :]
        c = P[:, 1, 1][:, None] + r_var[None, :]
        # d^2 = y^T S^-1 y  (squared Mahalanobis distance), closed-form 2x2 inverse
        det = a * c - b * b
        d2 = (c * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det
        dist_m = np.hypot(y0, y1)
        track_keys = np.array([t.key for t in self._tracks], dtype=object)
        same_class = track_keys[:, None] == np.array(keys, dtype=object)[None, :]
        hist_diff = np.abs(np.array([t.hist_peak for t in self._tracks])[:, None]
                           - np.array([tok.hist_peak for tok in tokens])[None, :])
        allowed = (dist_m <= p.max_gate_m) & same_class & (hist_diff <= p.max_hist_diff)
        feasible = (d2 <= p.gate_chi2) & allowed
        cost = d2
        manoeuvre = np.zeros_like(feasible)
        if p.manoeuvre_speed_mps > 0.0:
            # the manoeuvre hypothesis: S_m = S + tau^2 sigma_m^2 I; chosen where its negative log-likelihood
            # (d^2 + ln det S, plus manoeuvre_cost) is below the constant-velocity one
            m_var = self._manoeuvre_var(stamp_s)[:, None]
            am, cm = a + m_var, c + m_var
            det_m = am * cm - b * b
            d2_m = (cm * y0 * y0 - 2.0 * b * y0 * y1 + am * y1 * y1) / det_m
            cost_m = d2_m + np.log(det_m / det) + p.manoeuvre_cost
            feasible_m = (d2_m <= p.gate_chi2) & allowed
            manoeuvre = feasible_m & (~feasible | (cost_m < d2))
            cost = np.where(manoeuvre, cost_m, d2)
            feasible = feasible | feasible_m
        if not feasible.any():
            return [], [], []
        cost = cost + p.hist_cost_weight * (hist_diff / max(p.max_hist_diff, 1)) ** 2
        cost = np.where(feasible, cost, _INFEASIBLE)
        from scipy.optimize import linear_sum_assignment  # lazily: see the note on imports above

        rows, cols = linear_sum_assignment(cost)
        keep = feasible[rows, cols]
        rows, cols = rows[keep], cols[keep]
        return rows.tolist(), cols.tolist(), rows[manoeuvre[rows, cols]].tolist()


def _kalman(params: "TrackerParams", *, classes=None, ids=None) -> "KalmanTracker":
    return KalmanTracker(params.kalman, classes, ids)


def _paper(params: "TrackerParams", *, classes=None, ids=None) -> PaperTracker:
    return PaperTracker(params.paper, classes, ids)


#: kind -> factory(the ``TrackerParams``, *, class table, id generator): the tracker registry
TRACKERS: dict[str, Callable] = {"kalman": _kalman, "paper": _paper}


class TrackerParams(Params):
    """The ``tracker`` section: which tracker, and each tracker's own parameters."""

    kind: Literal[tuple(TRACKERS)] = "kalman"  # type: ignore[valid-type]  # the registry's names
    paper: PaperParams = Field(default_factory=PaperParams)
    kalman: KalmanParams = Field(default_factory=KalmanParams)


def make_tracker(kind: Optional[str] = None, params: Optional[TrackerParams] = None,
                 classes: Optional[ClassTable] = None, ids: Optional[IdGenerator] = None):
    """The tracker ``kind`` (default: ``params.kind``) with ``params``' settings (default: the defaults)."""
    params = params if params is not None else TrackerParams()
    return make_kind(TRACKERS, "tracker", kind or params.kind, params, classes=classes, ids=ids)

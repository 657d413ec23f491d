"""The default predictor (``adaptive``): constant velocity whose velocity window, damping and uncertainty are
learned online from the scene's own matured predictions.

Why: the data a robot gets are not alike (SPEC 9.1). On smooth tracks the last step is the best velocity; on
noisy ones (a tracker's output, a depth camera) the last step is mostly noise and a velocity over a second or
so halves the error; whether people keep walking straight or slow and turn decides whether damping the
velocity over the horizon helps or costs. No fixed setting fits all of them, and the predictor is never told
which data it has, so it measures.

How, per horizon h (``prediction.horizons_s``): every track keeps its measured positions (``Track.measured``).
At each new measurement a straight line is fitted by least squares over each window of ``windows_s`` (0 s:
the last two points; always at least two), giving a position now and a velocity. A candidate is (window,
shrink); it predicts p + shrink * v * h. Once a measurement is ``max(h)`` old it has matured: every
candidate's prediction from it is scored against where the track was at + h (interpolated between its
measurements), for every h at once, if the track then had ``min_measurements`` measurements (the samples a
prediction is needed for). Scores are pooled over the scene's tracks as paired differences against the prior
(the first window, shrink 1). A candidate replaces the prior only where its mean difference is below zero by
``confidence_z`` standard errors and by ``min_gain`` of the prior's mean error, so on little or ambiguous
evidence the predictor is the prior, and it never swaps on noise.

Uncertainty: the errors of the chosen candidates, divided by b = (sigma_floor_mps + speed) * h, are kept
(the last ``quantile_window``); sigma = q * b / 2 with q their 86.5 % quantile, so the 2-sigma circle holds
the nominal 86.5 % of the scene's errors and grows with speed and horizon. Until ``min_matured`` errors are
in, q is ``prior_quantile``.

Between horizons the candidates' lines are blended linearly (before the first and after the last, that
horizon's line), so the forecaster's closest-approach grid sees one continuous path. A track the tracker
judged still stays where it is; a track with fewer than two measurements seen gets the tracker's estimate. A
coasted frame (detector skipped) predicts from the last measurement to the frame's stamp plus the horizon.
One frame's tracks are fitted together and matured predictions scored in batches (the array work is per
call). State is per track id and scene-wide; ``reset`` forgets it (odometry jump).
"""
from __future__ import annotations

import bisect
from typing import Optional, Sequence

import numpy as np
from pydantic import Field, field_validator

from perception.horizons import DEFAULT_HORIZONS_S, check_horizons
from perception.params import Params
from perception.track_arrays import OnePoint, as_times, track_arrays
from perception.types import Track

_EPS_S = 1e-6      # stamps within this are the same instant (window edges, maturity)
_COVER = 0.865     # the 2-sigma share of a 2-D Gaussian: 1 - exp(-2)
_BATCH = 16        # matured predictions scored together


class _History:
    """One track's measurements (time order) and the candidate fits at each of them."""

    __slots__ = ("t", "x", "y", "pv", "next_origin", "count")

    def __init__(self) -> None:
        self.t: list[float] = []
        self.x: list[float] = []
        self.y: list[float] = []
        self.pv: list[np.ndarray] = []  # (windows, 4) fitted position and velocity at each measurement
        self.next_origin = 0            # the oldest measurement not yet matured
        self.count = 0                  # measurements ever taken (the lists keep the recent ones)

    def drop_before(self, t_s: float) -> None:
        n = bisect.bisect_left(self.t, t_s - _EPS_S, hi=self.next_origin)
        if n:
            del self.t[:n], self.x[:n], self.y[:n], self.pv[:n]
            self.next_origin -= n


class AdaptiveParams(Params):
    """The adaptive predictor's numbers (``prediction.adaptive``), chosen by leave-one-scene-out (README).

    The first window with shrink 1 is the prior, used until the scene shows a candidate is better."""

    windows_s: list[float] = Field(default_factory=lambda: [0.4, 0.0, 0.8, 1.2, 1.6, 2.4], min_length=1)
    shrinks: list[float] = Field(default_factory=lambda: [1.0, 0.98, 0.96, 0.94, 0.92, 0.9, 0.87, 0.84, 0.8],
                                 min_length=1)
    confidence_z: float = Field(4.0, ge=0.0, le=20.0)
    min_gain: float = Field(0.02, ge=0.0, le=1.0)
    min_matured: int = Field(30, ge=1, le=100000)
    min_measurements: int = Field(8, ge=2, le=10000)
    quantile_window: int = Field(1000, ge=10, le=100000)
    prior_quantile: float = Field(0.3, gt=0.0, le=100.0)
    sigma_floor_mps: float = Field(0.2, gt=0.0, le=10.0)

    @field_validator("windows_s")
    @classmethod
    def _windows_valid(cls, v: list[float]) -> list[float]:
        if any(w < 0 or w > 10 for w in v):
            raise ValueError("windows must be between 0 and 10 s")
        return v

    @field_validator("shrinks")
    @classmethod
    def _shrinks_valid(cls, v: list[float]) -> list[float]:
        if v[0] != 1.0 or any(not 0 < s <= 1.5 for s in v):
            raise ValueError("shrinks must be in (0, 1.5], the first 1.0 (the prior)")
        return v


class AdaptivePredictor(OnePoint):
    """``observe(tracks, stamp_s)`` each frame (the forecaster does), then ``predict_many`` as any predictor."""

    def __init__(self, params: AdaptiveParams = AdaptiveParams(),
                 horizons_s: Sequence[float] = DEFAULT_HORIZONS_S) -> None:
        """``horizons_s``: the config's (``check_horizons``); 0, "now", has nothing to learn: the learned
        horizons are the positive ones, and a list of 0 alone learns at the first default horizon."""
        self.params = a = params
        learned = [h for h in check_horizons(horizons_s) if h > 0]
        self.horizons = np.array(learned or [DEFAULT_HORIZONS_S[0]])
        self.windows = np.asarray(a.windows_s, dtype=float)
        self.shrinks = np.asarray(a.shrinks, dtype=float)
        self._hs = self.horizons[:, None, None, None] * self.shrinks[None, None, :, None]   # h * shrink
        self._rows = np.arange(self.horizons.size)
        self._pv_scale = np.ones((self.shrinks.size, 4))               # a shrink scales v, not p
        self._pv_scale[:, 2:4] = self.shrinks[:, None]
        self._h_list = [float(h) for h in self.horizons]            # plain floats for the per-track loops
        self._h_max = self._h_list[-1]
        self._w_max = float(self.windows.max())
        self._keep_s = self._w_max + 0.5   # for the fits; unmatured measurements stay too
        self.reset()

    def reset(self) -> None:
        na, nw, ns = self.horizons.size, self.windows.size, self.shrinks.size
        self._tracks: dict[int, _History] = {}
        self._n = np.zeros(na)                 # matured origins scored, per horizon
        self._sum = np.zeros((na, nw, ns))     # sum of (candidate error - prior error)
        self._sum2 = np.zeros((na, nw, ns))
        self._prior_sum = np.zeros(na)        # sum of the prior's errors
        self._choice = np.zeros((na, 2), dtype=int)
        self._errors = np.zeros((na, self.params.quantile_window))  # chosen candidate, normalised
        self._n_errors = 0
        self._q = np.full(na, self.params.prior_quantile)
        self._stale = self._q_stale = False
        self._pending: list[tuple[np.ndarray, list]] = []   # matured (fits, targets), not yet scored
        self._q_at = 0                          # _n_errors when q was last computed
        self._w_cache: Optional[tuple[bytes, np.ndarray]] = None

    # -- learning ---------------------------------------------------------------------------------------------

    def observe(self, tracks: Sequence[Track], stamp_s: float) -> None:
        """Take each track's new measurement (its ``last_stamp_s`` newer than the last one seen), score what
        has matured, forget tracks gone for longer than the longest horizon. One frame's tracks are fitted and
        scored together (a few array operations for all of them)."""
        if self._stale:
            self._update_choice()           # so this frame's matured errors are the chosen candidate's
        fresh: list[_History] = []
        for tr in tracks:
            h = self._tracks.get(tr.id)
            if h is None:
                h = self._tracks[tr.id] = _History()
            elif tr.last_stamp_s <= h.t[-1] + _EPS_S:
                continue
            xy = tr.measured if tr.measured is not None else tr.position
            h.t.append(float(tr.last_stamp_s))
            h.count += 1
            h.x.append(float(xy[0]))
            h.y.append(float(xy[1]))
            fresh.append(h)
        if fresh:
            a = self.params
            pv = self._fit(fresh)
            for i, h in enumerate(fresh):
                h.pv.append(pv[i])
                t_s = h.t[-1]
                while h.next_origin < len(h.t) - 1 and h.t[h.next_origin] + self._h_max <= t_s + _EPS_S:
                    j = h.next_origin
                    h.next_origin += 1
                    if h.count - (len(h.t) - j) + 1 >= a.min_measurements:   # the track's measurements up to j
                        self._mature(h, j)
            for h in fresh:
                h.drop_before(h.t[-1] - self._keep_s)
        gone = [i for i, h in self._tracks.items() if stamp_s - h.t[-1] > self._h_max]
        for i in gone:
            del self._tracks[i]

    def _fit(self, fresh: list[_History]) -> np.ndarray:
        """Least-squares lines over each window ending at each track's newest measurement: (tracks, windows, 4)
        positions and velocities. Histories are right-aligned in one padded array, so the newest two points of
        every track sit in the last two columns (a line needs two: they are always in)."""
        w_max = self._w_max
        spans = [min(bisect.bisect_left(h.t, h.t[-1] - w_max - _EPS_S), max(0, len(h.t) - 2)) for h in fresh]
        m = max(len(h.t) - lo for h, lo in zip(fresh, spans))
        rows_t, rows_x, rows_y, pads = [], [], [], []
        for h, lo in zip(fresh, spans):                                 # right-aligned, padded at the front
            pad = m - (len(h.t) - lo)
            pads.append(pad)
            rows_t.append([h.t[-1]] * pad + h.t[lo:])
            rows_x.append([0.0] * pad + h.x[lo:])
            rows_y.append([0.0] * pad + h.y[lo:])
        tt = np.array(rows_t)
        tt -= tt[:, -1:]                                                # time before the newest measurement
        x, y = np.array(rows_x), np.array(rows_y)
        valid = np.arange(m)[None, :] >= np.array(pads)[:, None]
        W = valid[:, None, :] & (tt[:, None, :] >= -self.windows[None, :, None] - _EPS_S)   # (f, nw, m)
        W[:, :, -2:] = valid[:, None, -2:]
        # every window's sums in one product: 1, t, t^2, x, y, t x, t y
        terms = np.stack([valid.astype(float), tt, tt * tt, x, y, tt * x, tt * y], axis=-1)   # (f, m, 7)
        s0, s1, s2, sx, sy, stx, sty = np.moveaxis(W.astype(float) @ terms, -1, 0)           # each (f, nw)
        den = s0 * s2 - s1 * s1
        line = den > 1e-12                                                                 # two distinct stamps
        safe = np.where(line, den, 1.0)
        vx = np.where(line, (s0 * stx - s1 * sx) / safe, 0.0)
        vy = np.where(line, (s0 * sty - s1 * sy) / safe, 0.0)
        n = np.maximum(s0, 1.0)
        return np.stack([(sx - vx * s1) / n, (sy - vy * s1) / n, vx, vy], axis=-1)       # (f, nw, 4)

    def _mature(self, h: _History, j: int) -> None:
        """Queue measurement ``j``'s fits with the track's positions at t_j + h (interpolated between the
        measurements either side; all there, as it has matured); scored in batches of ``_BATCH``."""
        t, x, y = h.t, h.x, h.y
        target = []
        for hz in self._h_list:
            q = t[j] + hz
            i = bisect.bisect_left(t, q - _EPS_S, lo=j + 1)
            f = min(1.0, max(0.0, (q - t[i - 1]) / max(t[i] - t[i - 1], 1e-12)))
            target.append((x[i - 1] + f * (x[i] - x[i - 1]), y[i - 1] + f * (y[i] - y[i - 1])))
        self._pending.append((h.pv[j], target))
        if len(self._pending) >= _BATCH:
            self._score()

    def _score(self) -> None:
        """Every candidate's prediction from each queued measurement against where its track was at + h."""
        batch, self._pending = self._pending, []
        if not batch:
            return
        pv = np.stack([b[0] for b in batch])                                              # (m, nw, 4)
        p, v = pv[..., 0:2], pv[..., 2:4]
        target = np.array([b[1] for b in batch])                                          # (m, na, 2)
        pred = p[:, None, :, None, :] + self._hs[None] * v[:, None, :, None, :]           # (m, na, nw, ns, 2)
        diff = pred - target[:, :, None, None, :]
        err = np.sqrt((diff * diff).sum(axis=-1))                                         # (m, na, nw, ns)
        d = err - err[:, :, :1, :1]
        self._n += len(batch)
        self._prior_sum += err[:, :, 0, 0].sum(axis=0)
        self._sum += d.sum(axis=0)
        self._sum2 += (d * d).sum(axis=0)
        c, s = self._choice[:, 0], self._choice[:, 1]
        chosen = err[:, self._rows, c, s]                                                  # (m, na)
        vc = v[:, c, :]                                                                    # (m, na, 2)
        speed = self.shrinks[s][None, :] * np.hypot(vc[..., 0], vc[..., 1])
        cols = (self._n_errors + np.arange(len(batch))) % self._errors.shape[1]
        self._errors[:, cols] = (chosen / self._base(speed, self.horizons[None, :])).T
        self._n_errors += len(batch)
        self._stale = self._q_stale = True

    def _base(self, speed, horizon):
        return (self.params.sigma_floor_mps + speed) * horizon

    def _update_choice(self) -> None:
        """The candidate per horizon: the prior unless significantly and materially better."""
        a = self.params
        self._stale = False
        n = np.maximum(self._n, 1.0)[:, None, None]
        mean = self._sum / n
        se = np.sqrt(np.maximum(self._sum2 / n - mean * mean, 0.0) / n)
        bound = mean + a.confidence_z * se + a.min_gain * (self._prior_sum[:, None, None] / n)
        bound[:, 0, 0] = 0.0
        best = np.argmin(bound.reshape(bound.shape[0], -1), axis=1)
        ready = self._n >= a.min_matured
        self._choice[ready, 0], self._choice[ready, 1] = np.divmod(best[ready], self.shrinks.size)

    def _update_quantile(self) -> None:
        """q: the 86.5 % quantile of the chosen candidates' normalised errors, once there are enough; recomputed
        after every ``min_matured`` new errors (it moves slowly)."""
        if self._n_errors < self.params.min_matured:
            return
        if self._n_errors - self._q_at < self.params.min_matured and self._q_at:
            return
        self._q_stale = False
        self._q_at = self._n_errors
        kept = self._errors[:, :min(self._n_errors, self._errors.shape[1])]
        self._q = np.quantile(kept, _COVER, axis=1)

    @property
    def choice(self) -> list[tuple[float, float, float]]:
        """(horizon s, window s, shrink) chosen now, one per horizon: what the scene has taught."""
        self._score()
        if self._stale:
            self._update_choice()
        return [(float(h), float(self.windows[c]), float(self.shrinks[s]))
                for h, (c, s) in zip(self.horizons, self._choice)]

    # -- predicting -------------------------------------------------------------------------------------------

    def predict_many(self, tracks: Sequence[Track], times_s, stamp_s: Optional[float] = None):
        """Positions (n, k, 2) and 1-sigma (n, k) at ``times_s`` after ``stamp_s`` (None: each track's own
        last measurement)."""
        T = as_times(times_s)
        if not tracks:
            return np.zeros((0, T.size, 2)), np.zeros((0, T.size))
        if self._stale:
            self._update_choice()
        if self._q_stale:
            self._update_quantile()
        P, V, _, var = track_arrays(tracks)
        c, s = self._choice[:, 0], self._choice[:, 1]
        n = len(tracks)
        lines = np.empty((n, self.horizons.size, 5))                  # per horizon: p, v, q * (floor + speed)
        lines[:, :, 0:2] = P[:, None, :]                               # the tracker's estimate, if not seen
        lines[:, :, 2:4] = V[:, None, :]
        lead = np.zeros(n)
        hist = [self._tracks.get(tr.id) for tr in tracks]
        seen = [i for i, (h, tr) in enumerate(zip(hist, tracks))       # a line from this track's last measurement
                if h is not None and len(h.t) >= 2 and abs(h.t[-1] - tr.last_stamp_s) <= _EPS_S]
        if seen:
            lines[seen, :, 0:4] = np.stack([hist[i].pv[-1] for i in seen])[:, c, :] * self._pv_scale[s]
            if stamp_s is not None:
                lead[seen] = np.maximum(0.0, stamp_s - np.array([tracks[i].last_stamp_s for i in seen]))
        lines[:, :, 4] = self._q * (np.hypot(lines[:, :, 2], lines[:, :, 3]) + self.params.sigma_floor_mps)
        Te = T[None, :] + lead[:, None]                                # (n, k) from the measurement
        if lead.any():
            w = _blend_weights(self.horizons, Te)                      # (n, k, na)
        else:                                                          # the forecaster's grid: one (k, na) for all
            if self._w_cache is None or self._w_cache[0] != T.tobytes():
                self._w_cache = (T.tobytes(), _blend_weights(self.horizons, T))
            w = self._w_cache[1]
        blend = np.matmul(w, lines)                                    # (n, k, 5): the horizons' lines blended
        moving = np.array([t.moving for t in tracks])
        pos = np.where(moving[:, None, None], blend[..., 0:2] + blend[..., 2:4] * Te[:, :, None], P[:, None, :])
        sigma = np.sqrt(var[:, None] + moving[:, None] * (blend[..., 4] * Te / 2.0) ** 2)
        return pos, sigma


def _blend_weights(horizons: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(..., na) weights of each horizon's line at times T: linear between neighbours, clamped outside."""
    na = horizons.size
    if na == 1:
        return np.ones(T.shape + (1,))
    x = np.interp(T, horizons, np.arange(na, dtype=float))          # fractional horizon index
    lo = np.minimum(np.floor(x).astype(int), na - 2)
    f = x - lo
    w = np.zeros(T.shape + (na,))
    np.put_along_axis(w, lo[..., None], (1.0 - f)[..., None], axis=-1)
    np.put_along_axis(w, lo[..., None] + 1, f[..., None], axis=-1)
    return w

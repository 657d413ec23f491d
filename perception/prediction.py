"""Where a track will be ``T`` seconds from now (SPEC 3.4): predictors behind the ``Predictor`` protocol.

- ``cv``: constant velocity, P(T) = P + v T.
- ``paper``: DeepSpatial eq. 9, d(T) = s T + a T^2 / 2 (speed s and acceleration a along the heading D),
  with the eq. 10 fix P(T) = P + d(T) [cos D, sin D] (the printed form puts d where the angle belongs).
  A decelerating object "is deemed to stop in the future" (DeepSpatial section III, Fig. 10): with a < 0,
  d(T) follows eq. 9 until the speed reaches zero at T* = s / |a| and stays at s^2 / (2 |a|) after it, so
  eq. 9 never makes an object walk backwards.
- ``adaptive`` (default, ``perception.adaptive_prediction``): constant velocity whose velocity window, damping
  and uncertainty are learned online from the scene's own matured predictions.
- ``damped``: the filter's velocity and acceleration (zero under the default ``cv`` motion model,
  which has no acceleration state), the acceleration capped at ``max_accel_mps2``
  and decaying with ``accel_time_constant_s``, the velocity itself relaxing with
  ``velocity_time_constant_s`` (people slow, stop and turn: on real pedestrians the straight-line
  extrapolation overshoots at 3-5 s), the speed capped at ``max_speed_mps``.

Every other predictor gives a 1-sigma uncertainty growing with the horizon:
sigma(T) = sqrt(tr(P_pos) / 2 + (speed_sigma_mps T)^2), ``speed_sigma_mps`` from its own section
(``prediction.cv``, ``prediction.paper``, ``prediction.damped``). A track the tracker judged still
(``Track.moving`` False: velocity and acceleration reported zero) stays where it is, with the position
part of that uncertainty only. ``predict_many`` is the vectorised form (tracks x times) the forecaster
uses; ``predict`` is the protocol's one-point form. ``observe`` (each frame's tracks, before predicting)
and ``reset`` are for a predictor that learns; the others ignore them.
"""
from __future__ import annotations

import math
from typing import Literal, Optional, Sequence

import numpy as np
from pydantic import Field, field_validator

from perception.adaptive_prediction import AdaptiveParams, AdaptivePredictor
from perception.horizons import DEFAULT_HORIZONS_S, check_horizons
from perception.params import Params, make_kind
from perception.track_arrays import OnePoint, as_times, track_arrays
from perception.types import Track


class FixedModelParams(Params):
    """A fixed model's uncertainty growth: the ``cv`` and ``paper`` sections (``damped`` adds its own numbers)."""

    speed_sigma_mps: float = Field(0.25, ge=0.0, le=10.0)


class DampedParams(FixedModelParams):
    """The ``damped`` section: the caps and time constants of the damped model (module docstring)."""

    accel_time_constant_s: float = Field(0.5, gt=0.0, le=100.0)
    velocity_time_constant_s: float = Field(30.0, gt=0.0, le=1.0e6)
    max_accel_mps2: float = Field(1.5, ge=0.0, le=100.0)
    max_speed_mps: float = Field(3.0, gt=0.0, le=100.0)


class _Base(OnePoint):
    """Shared protocol glue of the fixed models: the array form from a displacement, nothing to learn."""

    def __init__(self, params: FixedModelParams = FixedModelParams()) -> None:
        self.params = params

    def observe(self, tracks: Sequence[Track], stamp_s: float) -> None:
        """This frame's tracks: nothing to learn for a fixed model."""

    def reset(self) -> None:
        """Nothing to forget for a fixed model."""

    def predict_many(self, tracks: Sequence[Track], times_s,
                     stamp_s: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, k, 2) and 1-sigma uncertainties (n, k) of n tracks at k times from their positions."""
        T = as_times(times_s)
        if not tracks:
            return np.zeros((0, T.size, 2)), np.zeros((0, T.size))
        P, V, A, var = track_arrays(tracks)
        moving = np.array([t.moving for t in tracks], dtype=float)      # still: no displacement, no growth
        disp = self._displacement(V, A, T) * moving[:, None, None]       # (n, k, 2)
        sigma = np.sqrt(var[:, None] + moving[:, None] * (self.params.speed_sigma_mps * T[None, :]) ** 2)
        return P[:, None, :] + disp, sigma

    def _displacement(self, V: np.ndarray, A: np.ndarray, T: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class CvPredictor(_Base):
    """Constant velocity: P(T) = P + v T."""

    def _displacement(self, V, A, T):
        return V[:, None, :] * T[None, :, None]


class PaperPredictor(_Base):
    """DeepSpatial eq. 9 along the heading, with the eq. 10 fix; no cap, no damping; a decelerating object stops."""

    def _displacement(self, V, A, T):
        s = np.hypot(V[:, 0], V[:, 1])                                  # LV_t
        D = np.arctan2(V[:, 1], V[:, 0])                                # D_t
        safe = np.where(s > 1e-12, s, 1.0)
        a = np.where(s > 1e-12, (A * V).sum(axis=1) / safe, 0.0)        # ACC_t along the heading
        # eq. 9: Ob_d = LV_t T + ACC_t T^2 / 2, until a deceleration has brought the speed to zero at
        # T* = LV_t / |ACC_t| ("deemed to stop"): after T* the object stays where it stopped
        decel = a < 0.0
        t_stop = np.where(decel, s / np.where(decel, -a, 1.0), np.inf)
        Tc = np.minimum(T[None, :], t_stop[:, None])
        d = s[:, None] * Tc + a[:, None] * Tc ** 2 / 2.0
        # eq. 10 (fixed): P_p = P_t + Ob_d [cos D, sin D]
        u = np.stack([np.cos(D), np.sin(D)], axis=1)
        return d[:, :, None] * u[:, None, :]


class DampedPredictor(_Base):
    """Velocity relaxing with tau_v, acceleration capped and decaying with tau_a; speed capped."""

    def __init__(self, params: DampedParams = DampedParams()) -> None:
        super().__init__(params)

    def _displacement(self, V, A, T):
        p = self.params
        speed = np.hypot(V[:, 0], V[:, 1])
        V = V * np.minimum(1.0, p.max_speed_mps / np.maximum(speed, 1e-12))[:, None]
        amag = np.hypot(A[:, 0], A[:, 1])
        A = A * np.minimum(1.0, p.max_accel_mps2 / np.maximum(amag, 1e-12))[:, None]
        tau_a, tau_v = p.accel_time_constant_s, p.velocity_time_constant_s
        # integral of v0 exp(-t / tau_v): tau_v (1 - exp(-T / tau_v)); tau_v = inf -> T
        g_v = T if math.isinf(tau_v) else tau_v * -np.expm1(-T / tau_v)
        # double integral of a0 exp(-t / tau_a): tau_a (T - tau_a (1 - exp(-T / tau_a)))
        g_a = tau_a * (T + tau_a * np.expm1(-T / tau_a))
        disp = V[:, None, :] * g_v[None, :, None] + A[:, None, :] * g_a[None, :, None]
        # the speed cap holds along the path too: never further than max_speed * T
        dist = np.hypot(disp[..., 0], disp[..., 1])
        limit = p.max_speed_mps * T[None, :]
        scale = np.where(dist > limit, limit / np.maximum(dist, 1e-12), 1.0)
        return disp * scale[..., None]


#: kind -> factory(the ``PredictionParams``): the predictor registry; each reads its own section
PREDICTORS = {
    "cv": lambda p: CvPredictor(p.cv),
    "paper": lambda p: PaperPredictor(p.paper),
    "damped": lambda p: DampedPredictor(p.damped),
    "adaptive": lambda p: AdaptivePredictor(p.adaptive, p.horizons_s),
}


class PredictionParams(Params):
    """The ``prediction`` section: which predictor, the horizons (s; 0 = now), and each predictor's own settings."""

    kind: Literal[tuple(PREDICTORS)] = "adaptive"  # type: ignore[valid-type]  # the registry's names
    horizons_s: list[float] = Field(default_factory=lambda: list(DEFAULT_HORIZONS_S))
    adaptive: AdaptiveParams = Field(default_factory=AdaptiveParams)
    damped: DampedParams = Field(default_factory=DampedParams)
    cv: FixedModelParams = Field(default_factory=FixedModelParams)
    paper: FixedModelParams = Field(default_factory=FixedModelParams)

    @field_validator("horizons_s")
    @classmethod
    def _horizons_valid(cls, v: list[float]) -> list[float]:
        return check_horizons(v)


def make_predictor(kind: Optional[str] = None, params: Optional[PredictionParams] = None):
    """The predictor ``kind`` (default: ``params.kind``) with ``params``' settings (default: the defaults)."""
    params = params if params is not None else PredictionParams()
    return make_kind(PREDICTORS, "predictor", kind or params.kind, params)

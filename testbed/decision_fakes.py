"""Simple fakes for the decision-layer tests: tracks and a constant-velocity forecast, built by hand.

The real predictor lives in perception/prediction.py; these tests need forecasts whose numbers a reader can
check on paper, so they are computed here with constant velocity for object and robot.
"""
from __future__ import annotations

import math

from perception.types import Forecast, Prediction, RobotState, Track, TrackState


def track(tid=1, pos=(3.0, 0.0), vel=(0.0, 0.0), cls="person", stamp=0.0) -> Track:
    return Track(id=tid, class_name=cls, dynamic=True, alive=cls == "person", state=TrackState.CONFIRMED,
                 position=tuple(pos), velocity=tuple(vel), accel=(0.0, 0.0), covariance=(0.01, 0, 0, 0.01),
                 hits=5, misses=0, age_s=1.0, last_stamp_s=stamp)


def robot(x=0.0, y=0.0, yaw=0.0, v=0.0, stamp=0.0) -> RobotState:
    return RobotState(x, y, yaw, v_mps=v, w_radps=0.0, stamp_s=stamp)


def forecast(t: Track, r: RobotState, horizons=(1.0, 3.0, 5.0), threshold=0.5, step=0.1) -> Forecast:
    """Constant velocity for both; CPA sampled every ``step`` over [0, max horizon]."""
    rv = (r.v_mps * math.cos(r.yaw), r.v_mps * math.sin(r.yaw))

    def at(h):
        o = (t.position[0] + t.velocity[0] * h, t.position[1] + t.velocity[1] * h)
        rp = (r.x + rv[0] * h, r.y + rv[1] * h)
        return o, rp, math.hypot(o[0] - rp[0], o[1] - rp[1])

    preds = []
    for h in horizons:
        o, rp, d = at(h)
        preds.append(Prediction(t.id, h, o, 0.1 * h, rp, d, d < threshold))
    n = int(round(max(horizons) / step))
    cpa_t, cpa_d = min(((i * step, at(i * step)[2]) for i in range(n + 1)), key=lambda x: (x[1], x[0]))
    return Forecast(t.id, tuple(preds), cpa_t, cpa_d, cpa_d < threshold, threshold)


def scene(tracks, r, **kw):
    return list(tracks), [forecast(t, r, **kw) for t in tracks], r

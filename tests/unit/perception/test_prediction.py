"""The predictors alone: the papers' eq. 9 with its eq. 10 fix, the damped predictor's caps, the uncertainty
that grows with the horizon, and a bad kind, time or setting refused by name."""
import math

import numpy as np
import pytest

from perception.prediction import DampedParams, PredictionParams, make_predictor
from tests.unit.perception.test_collision import track


def test_paper_predictor_is_eq9_along_the_heading_with_the_eq10_fix():
    # speed 1 m/s heading +y, acceleration 0.5 m/s^2 along it: d(2) = 1*2 + 0.5*4/2 = 3
    pos, _ = make_predictor("paper").predict(track(pos=(1.0, 1.0), vel=(0.0, 1.0), accel=(0.0, 0.5)), 2.0)
    assert pos == pytest.approx((1.0, 4.0))

def test_paper_predictor_stops_a_decelerating_object_instead_of_walking_it_back():
    # DeepSpatial: "with a negative acceleration value, the object is deemed to stop in the future".
    # 1 m/s, -1 m/s^2: eq. 9 holds until the speed is zero at T* = 1 s (d = 0.5 m), then the object stays
    pred = make_predictor("paper")
    slowing = track(vel=(1.0, 0.0), accel=(-1.0, 0.0))
    before, _ = pred.predict(slowing, 0.5)
    assert before[0] == pytest.approx(0.5 - 0.125)
    for T in (1.0, 3.0, 5.0):
        pos, _ = pred.predict(slowing, T)
        assert pos == pytest.approx((0.5, 0.0))                # literal eq. 9 at 5 s would be -7.5 m
    pos_many, _ = pred.predict_many([slowing], [0.0, 1.0, 2.0, 5.0])
    assert np.all(np.diff(pos_many[0, :, 0]) >= 0.0)           # never backwards along the heading


def test_damped_predictor_caps_acceleration_and_speed():
    params = PredictionParams(damped=DampedParams(accel_time_constant_s=0.5, velocity_time_constant_s=1e6,
                                                  max_accel_mps2=1.0, max_speed_mps=2.0))  # 1e6 s: no damping to speak of
    pred = make_predictor("damped", params)
    wild = track(vel=(1.0, 0.0), accel=(50.0, 0.0))
    pos, _ = pred.predict(wild, 5.0)
    tau = 0.5
    expected = 1.0 * 5.0 + 1.0 * tau * (5.0 - tau * (1 - math.exp(-5.0 / tau)))
    assert pos[0] == pytest.approx(expected, rel=1e-5)
    fast, _ = pred.predict(track(vel=(10.0, 0.0)), 3.0)
    assert fast[0] == pytest.approx(6.0, rel=1e-5)        # 2 m/s cap


def test_uncertainty_grows_with_the_horizon():
    for kind in ("cv", "paper", "damped"):
        _, sigma = make_predictor(kind).predict_many([track(vel=(1.0, 0.0), var=0.01)], [0.0, 1.0, 3.0, 5.0])
        assert sigma[0, 0] == pytest.approx(0.1)
        assert np.all(np.diff(sigma[0]) > 0)


def test_bad_predictor_inputs_are_rejected_clearly():
    with pytest.raises(ValueError, match="unknown predictor"):
        make_predictor("magic")
    with pytest.raises(ValueError, match="times"):
        make_predictor("cv").predict(track(), -1.0)
    with pytest.raises(ValueError, match="damped.max_speed_mps"):
        PredictionParams(damped={"max_speed_mps": -1.0})
    with pytest.raises(ValueError, match=r"unknown predictor kind 'magic'; expected one of \['adaptive', 'cv'"):
        make_predictor("magic")

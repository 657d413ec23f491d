"""Collision per horizon (the Forecaster), the robot's unicycle path and the closest point of approach;
the predictors alone are tests/unit/perception/test_prediction.py."""
import math

import numpy as np
import pytest

from perception.collision import CollisionParams, Forecaster, closest_approach, robot_path
from perception.prediction import make_predictor
from perception.types import RobotState, Track, TrackState

STILL_ROBOT = RobotState(0.0, 0.0, 0.0)
HALF_METRE = CollisionParams(threshold_m=0.5, alive_threshold_m=0.5)


def track(pos=(0.0, 0.0), vel=(0.0, 0.0), accel=(0.0, 0.0), cls="person", tid=1, dynamic=True, alive=True,
          state=TrackState.CONFIRMED, var=0.0):
    return Track(id=tid, class_name=cls, dynamic=dynamic, alive=alive, state=state, position=pos, velocity=vel,
                 accel=accel, covariance=(var, 0.0, 0.0, var), hits=5, misses=0, age_s=1.0, last_stamp_s=0.0)


def by_horizon(forecast):
    return {p.horizon_s: p for p in forecast.predictions}


@pytest.mark.parametrize("kind", ["cv", "paper", "damped", "adaptive"])
def test_head_on_collision_at_3s_not_1s_and_the_5s_point_alone_misses_it(kind):
    # static robot, object 3.2 m ahead coming at 1 m/s, threshold 0.5 m
    f = Forecaster(make_predictor(kind), (1.0, 3.0, 5.0), HALF_METRE, 0.1)
    (fc,) = f.forecast([track(pos=(3.2, 0.0), vel=(-1.0, 0.0))], STILL_ROBOT, 0.0)
    h = by_horizon(fc)
    assert h[3.0].collision and not h[1.0].collision
    assert not h[5.0].collision            # the object is past the robot by then
    assert fc.cpa_collision and fc.collision
    assert fc.cpa_distance_m < 0.05
    # cv / paper / adaptive (a first sight: the tracker's velocity): exactly 3.2 s; damped relaxes the velocity (tau_v = 30 s), so it arrives a little later
    assert fc.cpa_time_s == pytest.approx(3.2, abs=0.01 if kind != "damped" else 0.25)


def test_pure_cv_math_of_the_head_on_case():
    (fc,) = Forecaster(make_predictor("cv"), (0.0, 1.0, 3.0, 5.0), HALF_METRE, 0.1).forecast(
        [track(pos=(3.2, 0.0), vel=(-1.0, 0.0))], STILL_ROBOT, 0.0)
    h = by_horizon(fc)
    assert [h[t].distance_m for t in (0.0, 1.0, 3.0, 5.0)] == pytest.approx([3.2, 2.2, 0.2, 1.8])
    assert h[0.0].position == pytest.approx((3.2, 0.0))
    assert fc.cpa_time_s == pytest.approx(3.2, abs=1e-9) and fc.cpa_distance_m == pytest.approx(0.0, abs=1e-9)


def test_a_crossing_between_horizons_is_caught_by_the_closest_approach():
    # passes 0.1 m from the robot at t = 2 s; at 1 s and 3 s it is ~1 m away
    f = Forecaster(make_predictor("cv"), (1.0, 3.0, 5.0), HALF_METRE, 0.1)
    (fc,) = f.forecast([track(pos=(-2.0, 0.1), vel=(1.0, 0.0))], STILL_ROBOT, 0.0)
    assert not any(p.collision for p in fc.predictions)
    assert fc.cpa_collision and fc.cpa_time_s == pytest.approx(2.0, abs=1e-9)
    assert fc.cpa_distance_m == pytest.approx(0.1, abs=1e-9)


def test_closest_approach_is_exact_inside_a_coarse_segment():
    times = np.array([0.0, 10.0])
    rel = np.array([[[-5.0, 0.3], [5.0, 0.3]]])
    t, d = closest_approach(rel, times)
    assert t[0] == pytest.approx(5.0) and d[0] == pytest.approx(0.3)


def test_robot_path_straight_and_exact_arc():
    straight = robot_path(RobotState(1.0, 2.0, math.pi / 2, v_mps=0.5), [0.0, 2.0])
    assert straight == pytest.approx(np.array([[1.0, 2.0], [1.0, 3.0]]))
    # quarter circle: v = 1, w = pi/2 for 1 s from heading 0 ends at (r, r) with r = 2 / pi
    r = 2 / math.pi
    arc = robot_path(RobotState(0.0, 0.0, 0.0, v_mps=1.0, w_radps=math.pi / 2), [1.0])
    assert arc[0] == pytest.approx([r, r])
    # w -> 0 joins the straight line continuously
    near = robot_path(RobotState(0.0, 0.0, 0.3, v_mps=1.0, w_radps=1e-7), [4.0])
    line = robot_path(RobotState(0.0, 0.0, 0.3, v_mps=1.0, w_radps=0.0), [4.0])
    assert near == pytest.approx(line, abs=1e-5)


def test_turning_robot_meets_the_object_on_its_arc():
    # robot turning left on a 1 m radius circle; an object sits still where the robot will be at 90 deg
    robot = RobotState(0.0, 0.0, 0.0, v_mps=1.0, w_radps=1.0)
    f = Forecaster(make_predictor("cv"), (1.0, 3.0, 5.0), HALF_METRE, 0.1)
    (fc,) = f.forecast([track(pos=(1.0, 1.0))], robot, 0.0)
    assert fc.cpa_collision and fc.cpa_time_s == pytest.approx(math.pi / 2, abs=0.05)
    # the papers' straight-line sensor motion would put the robot at (1.57, 0): 1.15 m away, no collision


def test_robot_is_propagated_from_its_own_stamp_to_the_frame_stamp():
    robot = RobotState(0.0, 0.0, 0.0, v_mps=1.0, stamp_s=9.5)
    f = Forecaster(make_predictor("cv"), (1.0,), HALF_METRE, 0.1)
    (fc,) = f.forecast([track(pos=(5.0, 0.0))], robot, 10.0)
    assert fc.predictions[0].robot_position == pytest.approx((1.5, 0.0))


def test_thresholds_per_class_and_alive_margin():
    p = CollisionParams(threshold_m=0.5, alive_threshold_m=0.8, class_thresholds_m={"Sports_Ball": 0.3})
    assert p.threshold_for("chair", alive=False) == 0.5
    assert p.threshold_for("person", alive=True) == 0.8
    assert p.threshold_for("sports ball", alive=False) == 0.3
    f = Forecaster(make_predictor("cv"), (1.0,), p, 0.1)
    near = [track(pos=(0.7, 0.0), tid=1, cls="person"), track(pos=(0.7, 0.0), tid=2, cls="chair", alive=False)]
    person, chair = f.forecast(near, STILL_ROBOT, 0.0)
    assert person.collision and not chair.collision
    assert person.threshold_m == 0.8 and chair.threshold_m == 0.5


def test_only_dynamic_non_tentative_tracks_are_forecast():
    tracks = [track(tid=1), track(tid=2, dynamic=False, cls="cup", alive=False),
              track(tid=3, state=TrackState.TENTATIVE), track(tid=4, state=TrackState.LOST)]
    ids = [fc.track_id for fc in Forecaster(make_predictor("cv"), (1.0, 3.0, 5.0), CollisionParams(), 0.1).forecast(tracks, STILL_ROBOT, 0.0)]
    assert ids == [1, 4]


def test_bad_inputs_are_rejected_clearly():
    with pytest.raises(ValueError, match="horizons"):
        Forecaster(make_predictor("cv"), [], CollisionParams(), 0.1)
    with pytest.raises(ValueError, match="away from the frame"):
        Forecaster(make_predictor("cv"), (1.0, 3.0, 5.0), CollisionParams(), 0.1).forecast([track()], RobotState(0.0, 0.0, 0.0, stamp_s=0.0), 1.0e9)
    with pytest.raises(ValueError, match="threshold_m"):
        CollisionParams(threshold_m=0.0)

"""Policies case by case, including the paper's own examples (DeepSpatial section IV, Fig. 14)."""
import pytest

from policies.base import Action, Decision
from policies.registry import POLICIES, PolicyParams
from policies.registry import make_policy as _make
from supervisor.config import Config
from testbed.decision_fakes import forecast, robot, scene, track

PARAMS = Config().policy.model_dump()
THRESHOLD_M = Config().collision.threshold_m


def make_policy(name, params):
    """The registry's policy ``name`` from a plain dict of the ``policy`` section (as a YAML file gives)."""
    return _make(name, PolicyParams(**params), threshold_m=THRESHOLD_M)


def paper():
    return make_policy("paper", PARAMS)


# ---- Decision and registry ----------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [
    dict(action=Action.STOP, reason="x", speed_scale=0.5),
    dict(action=Action.CONTINUE, reason="x", speed_scale=0.0),
    dict(action=Action.SLOW, reason="x", speed_scale=1.5),
    dict(action=Action.SLOW, reason="x", speed_scale=float("nan")),
])
def test_malformed_decision_is_rejected(kwargs):
    with pytest.raises(ValueError):
        Decision(**kwargs)


def test_registry_builds_every_policy_and_rejects_unknown():
    assert sorted(POLICIES) == ["none", "paper", "stop_circle", "ttc"]
    for name in POLICIES:
        assert make_policy(name, PARAMS).name == name
    with pytest.raises(ValueError, match=r"unknown policy kind 'magic'; expected one of \['none', 'paper', "
                                         r"'stop_circle', 'ttc'\]"):
        make_policy("magic", PARAMS)
    with pytest.raises(ValueError, match="'paper', 'ttc', 'stop_circle' or 'none'"):
        PolicyParams(kind="magic")                                    # the config refuses it too
    with pytest.raises(ValueError, match="paper.clear_distance_m"):
        make_policy("paper", {"paper": {"clear_distance_m": -1}})


# ---- paper: the application rules ---------------------------------------------------------------------

def test_paper_person_crossing_perpendicular_does_not_stop():
    # Fig. 14a: the sensor is still, the person walks across 2 m ahead, 1.2 m/s; predicted path never nears.
    tr, fc, r = scene([track(pos=(2.0, -1.0), vel=(0.0, 1.2))], robot())
    d = paper().decide(tr, fc, r)
    assert d.action is Action.CONTINUE


def test_paper_person_turning_towards_robot_stops():
    # Fig. 14b-d: first perpendicular (continue), then the person turns and heads for the sensor (stop).
    p = paper()
    tr, fc, r = scene([track(pos=(2.5, -0.5), vel=(0.0, 1.0))], robot())
    assert p.decide(tr, fc, r).action is Action.CONTINUE
    tr, fc, r = scene([track(pos=(2.5, 0.3), vel=(-0.8, -0.1))], robot())
    d = p.decide(tr, fc, r)
    assert d.action is Action.STOP and d.track_id == 1 and d.horizon_s == 3.0
    assert "track 1 (person)" in d.reason and "in 3 s" in d.reason


def test_paper_head_on_stops_at_the_earliest_horizon():
    tr, fc, r = scene([track(pos=(2.0, 0.0), vel=(-1.0, 0.0))], robot(v=0.5))
    d = paper().decide(tr, fc, r)
    # closing at 1.5 m/s from 2 m: 0.5 m at 1 s is not < 0.5, the CPA (0 m at 1.3 s) is: first hit 1.3 s
    assert d.action is Action.STOP and d.horizon_s == pytest.approx(1.3)


def test_paper_collision_now_has_horizon_zero():
    tr, fc, r = scene([track(pos=(0.3, 0.0))], robot())
    d = paper().decide(tr, fc, r)
    assert d.action is Action.STOP and d.horizon_s == 0.0 and "now" in d.reason


def test_paper_static_chair_out_of_reach_continues():
    tr, fc, r = scene([track(pos=(4.0, 1.0), cls="chair")], robot(v=0.3))
    assert paper().decide(tr, fc, r).action is Action.CONTINUE


def test_paper_static_chair_in_the_path_stops_because_the_robot_moves():
    tr, fc, r = scene([track(pos=(1.8, 0.0), cls="chair")], robot(v=0.5))
    d = paper().decide(tr, fc, r)
    # 3 s: robot at 1.5 m, 0.3 m from the chair
    assert d.action is Action.STOP and d.horizon_s == pytest.approx(3.0)
    tr, fc, r = scene([track(pos=(2.0, 0.0), cls="chair")], robot(v=0.5))
    # 3 s: 0.5 m is not < 0.5; the closest approach (4 s, 0 m) is beyond a still object's 3 s: not yet
    assert paper().decide(tr, fc, r).action is Action.CONTINUE
    papers = make_policy("paper", {**PARAMS, "paper": {**PARAMS["paper"], "still_horizon_s": 5.0}})
    d = papers.decide(tr, fc, r)
    assert d.action is Action.STOP and d.horizon_s == pytest.approx(4.0)   # every horizon: the papers' rule


def test_paper_approaching_without_collision_keeps_the_current_decision():
    p = paper()
    # A stop from a head-on person...
    tr, fc, r = scene([track(pos=(2.0, 0.0), vel=(-1.0, 0.0))], robot())
    assert p.decide(tr, fc, r).action is Action.STOP
    # ...who now approaches on a line passing 1 m beside the robot: no collision, but approaching -> keep STOP
    tr, fc, r = scene([track(pos=(4.0, 1.0), vel=(-0.5, 0.0))], robot())
    assert fc[0].collision is False
    assert p.decide(tr, fc, r).action is Action.STOP
    # ...then walks away: rule 2 -> CONTINUE
    tr, fc, r = scene([track(pos=(4.0, 1.0), vel=(0.5, 0.0))], robot())
    assert p.decide(tr, fc, r).action is Action.CONTINUE
    # and the same approaching object after a continue keeps CONTINUE
    tr, fc, r = scene([track(pos=(4.0, 1.0), vel=(-0.5, 0.0))], robot())
    assert p.decide(tr, fc, r).action is Action.CONTINUE


def test_paper_within_clear_distance_keeps_and_reset_forgets():
    p = make_policy("paper", {**PARAMS, "paper": {**PARAMS["paper"], "clear_distance_m": 1.0}})
    tr, fc, r = scene([track(pos=(0.3, 0.0))], robot())
    assert p.decide(tr, fc, r).action is Action.STOP
    # moving away but still within clear_distance_m (0.8 m < 1.0 m), no collision: keep STOP
    tr, fc, r = scene([track(pos=(0.8, 0.0), vel=(1.0, 0.0))], robot())
    assert not fc[0].collision
    assert p.decide(tr, fc, r).action is Action.STOP
    p.reset()
    assert p.last_decision.action is Action.CONTINUE
    assert p.decide(tr, fc, r).action is Action.CONTINUE


def test_paper_towards_uses_velocity_relative_to_the_robot():
    # Object moving away at 0.3 m/s but the robot chases it at 0.6 m/s: relative motion is towards.
    p = paper()
    p.reset(Decision.stop("earlier"))
    tr, fc, r = scene([track(pos=(5.0, 1.5), vel=(0.3, 0.0))], robot(v=0.6))
    assert not fc[0].collision
    assert p.decide(tr, fc, r).action is Action.STOP  # kept
    tr, fc, r = scene([track(pos=(5.0, 1.5), vel=(0.3, 0.0))], robot(v=0.0))
    assert p.decide(tr, fc, r).action is Action.CONTINUE


def test_paper_empty_scene_releases_and_forecast_without_track_still_stops():
    p = paper()
    p.reset(Decision.stop("earlier"))
    assert p.decide([], [], robot()).action is Action.CONTINUE
    t = track(tid=7, pos=(1.0, 0.0), vel=(-1.0, 0.0))
    d = p.decide([], [forecast(t, robot())], robot())
    assert d.action is Action.STOP and d.track_id == 7 and "unknown" in d.reason


def test_paper_picks_the_earliest_of_several_collisions():
    a = track(tid=1, pos=(4.5, 0.0), vel=(-1.0, 0.0))   # reaches the robot in ~4.5 s
    b = track(tid=2, pos=(1.2, 0.0), vel=(-1.0, 0.0))   # 0.2 m at the 1 s horizon
    tr, fc, r = scene([a, b], robot())
    d = paper().decide(tr, fc, r)
    assert d.track_id == 2 and d.horizon_s == 1.0 and "0.20 m" in d.reason


def test_paper_rule2_clears_a_person_walking_away_inside_the_alive_margin():
    # DeepSpatial section IV, rule 2: in motion, not towards the robot, farther than 0.5 m -> continue.
    # 0.6 m away walking off at 1 m/s: inside the 0.7 m alive margin "now", yet rule 2 says continue.
    alive = Config().collision.alive_threshold_m
    assert Config().policy.paper.clear_distance_m < 0.6 < alive
    tr, fc, r = scene([track(pos=(0.6, 0.0), vel=(1.0, 0.0))], robot(), threshold=alive)
    # no collision at 1/3/5 s; the closest approach is now (0 s), the 0 s check seen through the forecast
    assert not any(p.collision for p in fc[0].predictions) and fc[0].cpa_time_s == 0.0
    p = paper()
    p.reset(Decision.stop("earlier"))
    d = p.decide(tr, fc, r)
    assert d.action is Action.CONTINUE, d.reason
    # the same person standing still, or stepping towards the robot, is a collision now: stop
    for vel in ((0.0, 0.0), (-0.3, 0.0)):
        tr, fc, r = scene([track(pos=(0.6, 0.0), vel=vel)], robot(), threshold=alive)
        d = paper().decide(tr, fc, r)
        assert d.action is Action.STOP and d.horizon_s == 0.0, vel
    # walking away but within the rule's 0.5 m: rule 2 does not apply, the 0 s check stops
    tr, fc, r = scene([track(pos=(0.45, 0.0), vel=(1.0, 0.0))], robot(), threshold=alive)
    assert paper().decide(tr, fc, r).action is Action.STOP


def test_paper_rule2_precedence_through_the_real_forecaster():
    # the same case with the project's own forecaster and default collision section (alive margin 0.7 m)
    from perception.collision import CollisionParams, Forecaster
    from perception.prediction import make_predictor
    cfg = Config()
    f = Forecaster(make_predictor("damped", cfg.prediction), cfg.prediction.horizons_s, CollisionParams(), 0.1)
    r = robot()
    away = track(pos=(0.6, 0.0), vel=(1.0, 0.0))
    (fc,) = f.forecast([away], r, 0.0)
    assert fc.threshold_m == 0.7
    p = paper()
    p.reset(Decision.stop("earlier"))
    assert p.decide([away], [fc], r).action is Action.CONTINUE
    still = track(pos=(0.6, 0.0))
    (fc,) = f.forecast([still], r, 0.0)
    assert paper().decide([still], [fc], r).action is Action.STOP


def test_paper_rule2_does_not_hide_a_predicted_collision():
    # rule 2 only overrides the 0 s check: a walking-away object whose forecast collides later still stops
    # (here a hand-made forecast, as a turning robot would give)
    t = track(pos=(0.6, 0.0), vel=(1.0, 0.0))
    tr, fc, r = scene([t], robot(), threshold=0.7)
    p0 = fc[0].predictions[0]
    hit = type(p0)(p0.track_id, 3.0, p0.position, p0.sigma_m, p0.robot_position, 0.2, True)
    fc = [type(fc[0])(t.id, (fc[0].predictions[0], hit, fc[0].predictions[2]), 5.0, 5.0, False, 0.7)]
    d = paper().decide(tr, fc, r)
    assert d.action is Action.STOP and d.horizon_s == 3.0


def test_paper_closest_approach_is_ours_and_can_be_switched_off():
    # head-on from 2 m, closing at 1.5 m/s: 0.5 m at 1 s (not < 0.5), far past at 3 and 5 s; only the
    # closest approach (0 m at 1.3 s) sees the collision. The papers' rules alone check the horizons only.
    tr, fc, r = scene([track(pos=(2.0, 0.0), vel=(-1.0, 0.0))], robot(v=0.5))
    assert paper().decide(tr, fc, r).action is Action.STOP
    papers_only = make_policy("paper", {**PARAMS, "paper": {**PARAMS["paper"], "closest_approach": False}})
    assert papers_only.decide(tr, fc, r).action is Action.CONTINUE      # rule 3: approaching, keep


def test_paper_still_object_counts_up_to_still_horizon_s_a_moving_one_at_every_horizon():
    # robot at 0.5 m/s; a chair 2.45 m ahead meets it at 5 s only (0 m), a walker meets it at 5 s too
    def at(still_horizon_s):
        return make_policy("paper", {**PARAMS, "paper": {**PARAMS["paper"], "still_horizon_s": still_horizon_s,
                                                         "closest_approach": False}})
    chair = scene([track(pos=(2.45, 0.0), cls="chair")], robot(v=0.5))
    assert at(5.0).decide(*chair).action is Action.STOP          # the papers' horizons: 5 s counts
    assert at(3.0).decide(*chair).action is Action.CONTINUE      # still: 5 s is not yet the robot's concern
    assert at(3.0).candidates(*chair) == []                      # and no episode opens for it
    walker = scene([track(pos=(4.95, 0.0), vel=(-0.5, 0.0))], robot(v=0.5))
    d = at(3.0).decide(*walker)
    assert d.action is Action.STOP and d.horizon_s == 5.0          # moving: every horizon
    near = scene([track(pos=(0.9, 0.0))], robot(v=0.5))             # a person standing 0.9 m ahead
    d = at(3.0).decide(*near)
    assert d.action is Action.STOP and d.horizon_s == 1.0
    with_cpa = make_policy("paper", {**PARAMS, "paper": {**PARAMS["paper"], "still_horizon_s": 3.0}})
    assert with_cpa.candidates(*chair) == []                     # the closest approach (4.9 s) is cut too


# ---- ttc ----------------------------------------------------------------------------------------------

def ttc(**kw):
    return make_policy("ttc", {**PARAMS, "ttc": {**PARAMS["ttc"], **kw}})


def test_ttc_no_collision_continues():
    tr, fc, r = scene([track(pos=(2.0, -1.0), vel=(0.0, 1.2))], robot())
    assert ttc().decide(tr, fc, r).action is Action.CONTINUE


def test_ttc_slows_in_proportion_then_stops():
    # Static robot (no braking time): object at 4.5 m closing at 1 m/s, closest approach (0 m) at 4.5 s.
    p = ttc(stop_ttc_s=1.0, slow_ttc_s=5.0, min_scale=0.1)
    tr, fc, r = scene([track(pos=(4.5, 0.0), vel=(-1.0, 0.0))], robot())
    d = p.decide(tr, fc, r)
    assert d.action is Action.SLOW and d.track_id == 1
    assert d.speed_scale == pytest.approx((4.5 - 1.0) / (5.0 - 1.0))
    tr, fc, r = scene([track(pos=(2.5, 0.0), vel=(-1.0, 0.0))], robot())
    d2 = p.decide(tr, fc, r)
    assert d2.action is Action.SLOW and d2.speed_scale < d.speed_scale
    tr, fc, r = scene([track(pos=(1.4, 0.0), vel=(-1.0, 0.0))], robot())
    assert p.decide(tr, fc, r).action is Action.STOP  # t_c = 1.0 s <= stop_ttc_s


def test_ttc_scale_never_below_min_scale():
    p = ttc(stop_ttc_s=1.0, slow_ttc_s=5.0, min_scale=0.5)
    tr, fc, r = scene([track(pos=(1.7, 0.0), vel=(-1.0, 0.0))], robot())  # t_c = 1.3 s -> raw 0.075
    d = p.decide(tr, fc, r)
    assert d.action is Action.SLOW and d.speed_scale == 0.5


def test_ttc_braking_time_pushes_the_stop_out():
    # Closing at 1.3 m/s from 2.8 m: closest approach at 2.2 s (sampled). Robot at 0.8 m/s:
    # with 0.8 m/s^2 braking takes 1 s, t_stop = 1.5 + 1 = 2.5 s -> stop; with 20 m/s^2, t_stop = 1.54 s -> slow.
    tr, fc, r = scene([track(pos=(2.8, 0.0), vel=(-0.5, 0.0))], robot(v=0.8))
    assert fc[0].cpa_time_s == pytest.approx(2.2)
    assert ttc(stop_ttc_s=1.5, slow_ttc_s=4.0, max_decel_mps2=0.8).decide(tr, fc, r).action is Action.STOP
    assert ttc(stop_ttc_s=1.5, slow_ttc_s=4.0, max_decel_mps2=20.0).decide(tr, fc, r).action is Action.SLOW


def test_ttc_stopping_distance_floor():
    # Fast robot (2 m/s, 0.8 m/s^2 -> 2.5 m to stop), static obstacle 2.5 m ahead: stop at once.
    p = ttc(stop_ttc_s=0.0, slow_ttc_s=1.0, max_decel_mps2=0.8)
    tr, fc, r = scene([track(pos=(2.5, 0.0), cls="chair")], robot(v=2.0))
    assert p.braking(r) == pytest.approx((2.5, 2.5))
    assert p.decide(tr, fc, r).action is Action.STOP


# ---- stop circle and none -----------------------------------------------------------------------------

def test_stop_circle_stops_for_anything_inside_whatever_it_does():
    p = make_policy("stop_circle", PARAMS)  # radius 1.0 m
    tr, fc, r = scene([track(pos=(0.9, 0.0), vel=(2.0, 0.0))], robot())  # inside, leaving fast
    d = p.decide(tr, fc, r)
    assert d.action is Action.STOP and d.track_id == 1
    tr, fc, r = scene([track(pos=(1.5, 0.0), vel=(-3.0, 0.0))], robot())  # outside, incoming fast
    assert p.decide(tr, fc, r).action is Action.CONTINUE


def test_none_always_continues():
    tr, fc, r = scene([track(pos=(0.1, 0.0), vel=(-1.0, 0.0))], robot())
    assert make_policy("none", PARAMS).decide(tr, fc, r).action is Action.CONTINUE


@pytest.mark.parametrize("name", ["paper", "ttc", "stop_circle", "none"])
def test_decisions_are_deterministic(name):
    tr, fc, r = scene([track(pos=(2.0, 0.2), vel=(-0.7, 0.0)), track(2, pos=(3.0, 2.0))], robot(v=0.3))
    assert make_policy(name, PARAMS).decide(tr, fc, r) == make_policy(name, PARAMS).decide(tr, fc, r)

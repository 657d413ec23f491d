"""SPEC 9.3 metrics on hand-made run logs, where the right answer is known by construction."""
import math

import numpy as np
import pytest

from sim.bench import metrics
from sim.runlog import RunLog

DT = 0.1


def make_log(x, v, gated_v, actors=(), requested_v=None, radius=0.3):
    """A robot on the x axis (heading +x) at positions ``x`` with speed ``v``; ``actors`` is a list of
    (name, radius, positions (N, 2), velocities (N, 2))."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    robot = np.zeros((n, 5))
    robot[:, 0], robot[:, 3] = x, v
    req = np.zeros((n, 2))
    req[:, 0] = 0.5 if requested_v is None else requested_v
    gated = np.zeros((n, 2))
    gated[:, 0] = gated_v
    pos = np.array([a[2] for a in actors], dtype=float).transpose(1, 0, 2) if actors else np.zeros((n, 0, 2))
    vel = np.array([a[3] for a in actors], dtype=float).transpose(1, 0, 2) if actors else np.zeros((n, 0, 2))
    return RunLog("hand", 0, DT, radius, np.arange(n) * DT, robot, req, gated, [""] * n,
                  [a[0] for a in actors], ["person"] * len(actors), np.array([a[1] for a in actors], dtype=float),
                  pos, vel)


def static_actor(name, xy, n, radius=0.25):
    return (name, radius, np.tile(xy, (n, 1)), np.zeros((n, 2)))


def test_contact_counts_only_while_the_robot_moves():
    n = 30
    x = np.minimum(np.arange(n) * 0.05, 1.0)            # drives 1 m, then stands
    v = np.where(np.arange(n) * 0.05 < 1.0, 0.5, 0.0)
    moving_into = make_log(x, v, v, [static_actor("p", (1.4, 0.0), n)])
    (c,) = metrics.collisions(moving_into)
    assert c.actor == "p" and c.robot_speed_mps == 0.5 and c.min_distance_m == pytest.approx(0.45)
    walked_into = make_log(np.zeros(n), 0.0, 0.0, [static_actor("p", (0.3, 0.0), n)])
    assert metrics.collisions(walked_into) == []
    # Just outside contact (0.55 m) is not a collision, just inside is.
    assert metrics.collisions(make_log(np.zeros(n), 0.5, 0.5, [static_actor("p", (0.551, 0.0), n)])) == []
    assert len(metrics.collisions(make_log(np.zeros(n), 0.5, 0.5, [static_actor("p", (0.549, 0.0), n)]))) == 1


def test_two_separate_contacts_are_two_collisions_and_absent_actors_are_ignored():
    n = 20
    pos = np.full((n, 2), np.nan)
    pos[2:5] = (0.2, 0.0)
    pos[10:12] = (0.0, 0.3)
    log = make_log(np.zeros(n), 0.4, 0.4, [("p", 0.25, pos, np.zeros((n, 2)))])
    cols = metrics.collisions(log)
    assert [(c.t_start_s, c.t_end_s) for c in cols] == [pytest.approx((0.2, 0.5)), pytest.approx((1.0, 1.2))]
    clearance, centre = metrics.min_separation(log)
    assert centre == pytest.approx(0.2) and clearance == pytest.approx(0.2 - 0.55)


def test_min_separation_without_actors_is_infinite():
    assert metrics.min_separation(make_log(np.zeros(5), 0.0, 0.0)) == (math.inf, math.inf)


def test_stops_exclude_the_start_up_hold_and_measure_time():
    n = 40
    gated = np.full(n, 0.5)
    gated[:3] = 0.0      # start-up hold: not a stop
    gated[10:15] = 0.0   # a 0.5 s stop
    gated[30:] = 0.0     # a stop to the end
    log = make_log(np.arange(n) * 0.05, 0.5, gated)
    st = metrics.stops(log)
    assert [(s.t_start_s, s.duration_s) for s in st] == [pytest.approx((1.0, 0.5)), pytest.approx((3.0, 1.0))]
    # Zero output while the navigator asks for zero is no stop.
    assert metrics.stops(make_log(np.zeros(n), 0.0, np.where(np.arange(n) < 5, 0.3, 0.0), requested_v=0.3 *
                                  (np.arange(n) < 5))) == []


def test_a_stop_for_a_far_static_object_is_unnecessary_and_for_an_oncoming_one_is_not():
    n = 20
    gated = np.where((np.arange(n) >= 5) & (np.arange(n) < 10), 0.0, 0.5)
    beside = make_log(np.zeros(n), 0.0, gated, [static_actor("chair", (1.0, 1.0), n)])
    (s,) = metrics.stops(beside)
    assert not s.necessary
    # A person 3 m ahead walking at the robot at 1 m/s: robot (requested 0.5 m/s) and person meet in 2 s.
    t = np.arange(n) * DT
    oncoming = ("p", 0.25, np.stack([3.0 - t, np.zeros(n)], axis=1), np.tile((-1.0, 0.0), (n, 1)))
    (s,) = metrics.stops(make_log(np.zeros(n), 0.0, gated, [oncoming]))
    assert s.necessary
    # With a horizon shorter than the meeting the same stop was not needed.
    (s,) = metrics.stops(make_log(np.zeros(n), 0.0, gated, [oncoming]), horizon_s=1.0)
    assert not s.necessary


def test_collision_course_follows_the_robot_turning():
    """A robot turning left at (0.5 m/s, 0.5 rad/s) drives a 1 m circle round (0, 1): it reaches
    (1, 1) after pi/2 * 2 = 3.1 s and never comes near (1, -1)."""
    n = 3
    robot_log = make_log(np.zeros(n), 0.5, 0.5, [static_actor("left", (1.0, 1.0), n, 0.1),
                                                 static_actor("right", (1.0, -1.0), n, 0.1)])
    robot_log.robot[:, 4] = 0.5
    assert metrics.collision_course(robot_log, 5.0, "true").all()
    assert not metrics.collision_course(robot_log, 2.0, "true").any()  # not yet within 2 s
    robot_log.actor_pos[:, 0] = np.nan  # only the right-hand one left
    assert not metrics.collision_course(robot_log, 5.0, "true").any()
    with pytest.raises(ValueError):
        metrics.collision_course(robot_log, 5.0, "planned")


def test_reaction_time_from_collision_course_to_first_zero():
    n = 30
    x = np.arange(n) * 0.05
    gated = np.where(np.arange(n) >= 7, 0.0, 0.5)
    log = make_log(x, 0.5, gated, [static_actor("p", (2.5, 0.0), n)])   # contact in 3.9 s: a course from t = 0
    times, missed = metrics.reaction_times(log)
    assert times == [pytest.approx(0.7)] and missed == 0
    times, missed = metrics.reaction_times(make_log(x, 0.5, 0.5, [static_actor("p", (2.5, 0.0), n)]))
    assert times == [] and missed == 1
    # Seen onset: the same course, but the actor only comes into view at step 10.
    log.actor_in_view = np.arange(n)[:, None] >= 10
    assert metrics.reaction_times(log, onset="in_view") == ([0.0], 0)
    log.actor_in_view = np.arange(n)[:, None] >= 3
    assert metrics.reaction_times(log, onset="in_view") == ([pytest.approx(0.4)], 0)
    with pytest.raises(ValueError):
        metrics.reaction_times(make_log(x, 0.5, gated), onset="in_view")  # no visibility in the log
    # A slow-down (half the request) from 0.3 s is a slow-down reaction, not a stop.
    slowed = make_log(x, 0.5, np.where(np.arange(n) >= 3, 0.25, 0.5), [static_actor("p", (2.5, 0.0), n)])
    assert metrics.reaction_times(slowed, to="restrict") == ([pytest.approx(0.3)], 0)
    assert metrics.reaction_times(slowed) == ([], 1)
    with pytest.raises(ValueError):
        metrics.reaction_times(slowed, to="later")
    # A stopped robot is not on a collision course with a static object.
    assert metrics.reaction_times(make_log(np.zeros(n), 0.0, 0.0, [static_actor("p", (1.0, 0.0), n)])) == ([], 0)


def test_overspeed_counts_outputs_beyond_the_request():
    n = 5
    log = make_log(np.zeros(n), 0.5, [0.5, 0.6, 0.0, -0.1, 0.2], requested_v=0.5)
    assert metrics.overspeed_steps(log) == 2


def test_summary_and_json_round_trip(tmp_path):
    n = 30
    t = np.arange(n) * DT
    oncoming = ("p", 0.25, np.stack([3.0 - t, np.zeros(n)], axis=1), np.tile((-1.0, 0.0), (n, 1)))
    log = make_log(np.arange(n) * 0.05, 0.5, np.where(np.arange(n) >= 4, 0.0, 0.5), [oncoming])
    log.actor_pos[:2] = np.nan
    log.finished_t_s = None
    m = metrics.summarize(log)
    assert m.stop_count == 1 and m.unnecessary_stops == 0 and m.median_reaction_s == pytest.approx(0.2)
    assert m.as_dict()["median_reaction_s"] == pytest.approx(0.2)
    log.actor_in_view = np.ones((n, 1), dtype=bool)
    m = metrics.summarize(log)
    assert m.seen_reaction_times_s == m.reaction_times_s
    log.save(tmp_path / "run.json")
    back = RunLog.load(tmp_path / "run.json")
    assert metrics.summarize(back) == m
    assert np.isnan(back.actor_pos[0, 0, 0]) and back.actor_pos.shape == log.actor_pos.shape
    assert back.actor_in_view.dtype == bool and back.actor_in_view.all()


def test_run_log_rejects_inconsistent_shapes():
    log = make_log(np.zeros(4), 0.0, 0.0)
    with pytest.raises(ValueError, match="requested"):
        RunLog("x", 0, DT, 0.3, log.t_s, log.robot, log.requested[:2], log.gated, log.state, [], [],
               np.zeros(0), log.actor_pos, log.actor_vel)


# Point of no return. Head-on along x: the robot at v0 brakes at a, so it is still moving (> 0.05 m/s)
# for tau_m = (v0 - 0.05) / a and covers v0 tau_m - a tau_m^2 / 2; the person closes at u the whole time.
# The gap shrinks monotonically over [0, tau_m], so contact is unavoidable iff the gap now is below
# D* = R + (u + v0) tau_m - a tau_m^2 / 2 (R = robot + actor radius).
def _no_return_gap(v0, u, a, reach, moving=0.05):
    tau_m = (v0 - moving) / a
    return reach + (u + v0) * tau_m - 0.5 * a * tau_m ** 2


def _head_on(n, v0, u, d0, gated):
    t = np.arange(n) * DT
    person = ("p", 0.25, np.stack([d0 - u * t, np.zeros(n)], axis=1), np.tile((-u, 0.0), (n, 1)))
    return make_log(v0 * t, v0, gated, [person], requested_v=v0)


def test_no_return_onset_head_on_matches_the_closed_form():
    v0, u, a, d0, n = 1.0, 1.0, 1.5, 5.0, 30
    d_star = _no_return_gap(v0, u, a, 0.55)                 # 1.516 m
    t_star = (d0 - d_star) / (u + v0)                        # gap = d0 - (u + v0) t reaches D* at 1.742 s
    onset = float(np.arange(n)[metrics.no_return(_head_on(n, v0, u, d0, v0), a)][0] * DT)
    assert onset == pytest.approx(math.ceil(t_star / DT) * DT) and 0 <= onset - t_star < DT   # 1.8 s
    # Static object: only the robot closes; a harder brake moves the point of no return later.
    for decel in (1.5, 3.0):
        d_star = _no_return_gap(v0, 0.0, decel, 0.55)
        log = make_log(v0 * np.arange(n) * DT, v0, v0, [static_actor("box", (3.0, 0.0), n)], requested_v=v0)
        onset = float(np.flatnonzero(metrics.no_return(log, decel))[0] * DT)
        assert onset == pytest.approx(math.ceil((3.0 - d_star) / v0 / DT) * DT)   # 2.2 s, then 2.3 s
    # Contact at a standstill (or at a crawl) is no collision, so it is never a point of no return.
    assert not metrics.no_return(make_log(np.zeros(n), 0.04, 0.0, [static_actor("box", (0.3, 0.0), n)])).any()
    with pytest.raises(ValueError):
        metrics.no_return(log, 0.0)


def test_no_return_brakes_along_the_current_arc():
    """Turning left at (1 m/s, 1.5 rad/s) the robot brakes along a circle of radius 2/3 m for 0.333 m, ending at
    heading 0.499 rad, (0.319, 0.081). A small object 0.3 m beyond that end, straight ahead of it, cannot be
    missed; its mirror image on the right is 0.40 m away at the closest (> 0.35), though braking in a straight
    line would have touched both (0.336 m)."""
    n, v0, w0, a = 3, 1.0, 1.5, 1.5
    tau_m = (v0 - 0.05) / a
    s = v0 * tau_m - 0.5 * a * tau_m ** 2
    r, th = v0 / w0, w0 / v0 * s
    end = np.array([r * math.sin(th), r * (1 - math.cos(th))]) + 0.3 * np.array([math.cos(th), math.sin(th)])
    for xy, expected in ((end, True), (end * (1, -1), False)):
        log = make_log(np.zeros(n), v0, v0, [static_actor("o", xy, n, 0.05)])
        log.robot[:, 4] = w0
        assert metrics.no_return(log, a).all() == expected
        log.robot[:, 4] = 0.0
        assert metrics.no_return(log, a).all()


def test_no_return_reaction_is_negative_when_the_stop_came_first():
    v0, u, a, d0, n = 1.0, 1.0, 1.5, 5.0, 30              # point of no return at 1.8 s (test above)
    early = _head_on(n, v0, u, d0, np.where(np.arange(n) >= 15, 0.0, v0))   # zero from 1.5 s, still in effect
    nr = metrics.no_return_reactions(early, decel_mps2=a)
    assert nr.reached_s == (pytest.approx(-0.3),) and nr.pre_empted_s == () and nr.missed == 0
    late = _head_on(n, v0, u, d0, np.where(np.arange(n) >= 20, 0.0, v0))
    assert metrics.no_return_reactions(late, decel_mps2=a).reached_s == (pytest.approx(0.2),)
    never = metrics.no_return_reactions(_head_on(n, v0, u, d0, v0), decel_mps2=a)
    assert never.reached_s == () and never.missed == 1


def test_a_stop_before_the_point_of_no_return_is_measured_on_its_counterfactual():
    """The robot drives at 0.5 m/s towards a box at x = 2 m and is stopped at t = 1 s (x = 0.5 m), braking at
    1.5 m/s^2: the run never reaches a point of no return. Had it gone on at the requested 0.5 m/s, the gap
    1.5 m - 0.5 tau would have fallen below D* = 0.6325 m at tau = 1.735 s: margin -1.8 s on the 0.1 s grid."""
    n, a, z = 40, 1.5, 10
    v = np.concatenate([np.full(z, 0.5), np.maximum(0.5 - a * DT * np.arange(n - z), 0.0)])
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
    gated = np.where(np.arange(n) >= z, 0.0, 0.5)
    log = make_log(x, v, gated, [static_actor("box", (2.0, 0.0), n)])
    assert not metrics.no_return(log, a).any()
    d_star = _no_return_gap(0.5, 0.0, a, 0.55)
    nr = metrics.no_return_reactions(log, decel_mps2=a)
    assert nr.reached_s == () and nr.missed == 0
    assert nr.pre_empted_s == (pytest.approx(-math.ceil((2.0 - 0.5 - d_star) / 0.5 / DT) * DT),)
    m = metrics.summarize(log, decel_mps2=a)
    assert m.median_no_return_reaction_s == pytest.approx(-1.8) and m.as_dict()["pre_empted_margins_s"] == [
        pytest.approx(-1.8)]
    # A horizon shorter than the counterfactual's way to the point of no return: no hazard, no value.
    assert metrics.no_return_reactions(log, horizon_s=1.0, decel_mps2=a).pre_empted_s == ()
    # A stop for a chair beside the path pre-empts nothing.
    beside = make_log(x, v, gated, [static_actor("chair", (1.0, 1.0), n)])
    assert metrics.no_return_reactions(beside, decel_mps2=a) == metrics.NoReturnReactions((), (), 0)

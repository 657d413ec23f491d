"""The default Kalman tracker and the papers' tracker: association, life cycle, kinematics, invariants."""
import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perception.collision import CollisionParams
from perception.pipeline import Pipeline, PipelineParams
from perception.tracking import KalmanParams, KalmanTracker, TrackerParams, make_tracker
from perception.tracking_paper import PaperParams, PaperTracker
from perception.types import Box, RobotState, Token, TrackState

BOX = Box(10.0, 10.0, 4.0, 8.0)


def tok(x, y, t, cls="person", hist=100):
    return Token(class_name=cls, score=0.9, box=BOX, stamp_s=t, position=(x, y, 0.0), hist_peak=hist)


def by_id(tracks):
    return {t.id: t for t in tracks}


# --- REQUIRED (a): head-on approach through the real tracker fed noisy tokens --------------------------

def test_head_on_approach_through_the_real_tracker_with_noisy_tokens():
    rng = np.random.default_rng(7)
    params = PipelineParams(collision=CollisionParams(threshold_m=0.5, alive_threshold_m=0.5))
    pipe = Pipeline.build(params)
    # 10 Hz, 1 m/s towards the static robot, 2 cm noise, from 4.2 m until it is 3.2 m away
    for k in range(11):
        t = k * 0.1
        x, y = 4.2 - t + rng.normal(0, 0.02), rng.normal(0, 0.02)
        frame = pipe.step([tok(x, y, t)], t, RobotState(0.0, 0.0, 0.0, stamp_s=t))
    (fc,) = frame.forecasts
    (tr,) = frame.tracks
    assert tr.state is TrackState.CONFIRMED and tr.speed_mps == pytest.approx(1.0, abs=0.15)
    assert abs(abs(tr.heading_rad) - math.pi) < 0.15
    h = {p.horizon_s: p for p in fc.predictions}
    assert h[3.0].collision and not h[1.0].collision and not h[5.0].collision
    assert fc.cpa_collision
    assert fc.cpa_time_s == pytest.approx(3.2, abs=0.4) and fc.cpa_distance_m < 0.2
    assert set(frame.timings_ms) >= {"tracking", "prediction", "total"}


# --- REQUIRED (b): two people side by side, 0.6 m apart, 10 s at 10 Hz ---------------------------------

def side_by_side_frames(seed=3, noise_m=0.03):
    """Back and forth along x (peak speed 1 m/s), 0.6 m apart in y; token order shuffled each frame."""
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(101):
        t = k * 0.1
        x = 2.0 + 1.6 * math.sin(2 * math.pi * t / 10.0)
        people = [(0, x, 0.0), (1, x, 0.6)]
        if rng.random() < 0.5:
            people.reverse()
        frames.append((t, [(who, x + rng.normal(0, noise_m), y + rng.normal(0, noise_m)) for who, x, y in people]))
    return frames


def identity_switches(tracker, frames):
    """How many times a person's track id changed, and the ids each person ended with."""
    last, switches = {}, 0
    for t, people in frames:
        tracker.update([tok(x, y, t) for _, x, y in people], t)
        for (who, _, _), tid in zip(people, tracker.assignment):
            if who in last and last[who] != tid:
                switches += 1
            last[who] = tid
    return switches, last


def test_two_people_side_by_side_keep_their_identities_with_the_default_tracker(record_property):
    frames = side_by_side_frames()
    switches, last = identity_switches(KalmanTracker(), frames)
    assert switches == 0 and last[0] != last[1]
    # what the papers' tracker does on the same walk (reported, not asserted)
    report = {}
    for name, params in (("paper 0.7 m gate (I3P)", PaperParams()),
                         ("paper 0.15 m gate (DeepSpatial, 10 Hz)", PaperParams(max_distance_m=0.15))):
        report[name] = identity_switches(PaperTracker(params), frames)[0]
    print(f"side by side, 101 frames: default 0 identity switches; {report}")
    record_property("paper_identity_switches", report)


# --- life cycle, classes, histogram, ids -------------------------------------------------------------

def test_tentative_confirmed_lost_deleted():
    tr = KalmanTracker(KalmanParams(confirm_s=0.2, max_coast_s=0.25))
    states = [tr.update([tok(0.1 * k, 0.0, 0.1 * k)], 0.1 * k)[0].state for k in range(3)]
    assert states == [TrackState.TENTATIVE, TrackState.TENTATIVE, TrackState.CONFIRMED]   # measured over 0.2 s
    (lost,) = tr.update([], 0.3)
    assert lost.state is TrackState.LOST and lost.misses == 1
    assert lost.position[0] == pytest.approx(0.3, abs=0.05)      # coasting: predicted to the frame stamp
    assert lost.last_stamp_s == pytest.approx(0.2)
    assert len(tr.update([], 0.4)) == 1
    assert tr.update([], 0.5) == []                               # 0.3 s since the last measurement > 0.25 s


def test_life_cycle_counts_seconds_so_15_and_30_hz_alike():
    """Confirmed after confirm_s of measurements, deleted max_coast_s after the last: the same times at
    15 and 30 Hz (within a frame), not the same number of frames."""
    for hz in (15.0, 30.0):
        tr = KalmanTracker(KalmanParams(confirm_s=0.2, max_coast_s=0.4))
        k = 0
        while tr.update([tok(k / hz, 0.0, k / hz)], k / hz)[0].state is TrackState.TENTATIVE:
            k += 1
        assert 0.2 <= k / hz < 0.2 + 1.0 / hz
        last, alive = k / hz, True
        while alive:
            k += 1
            alive = bool(tr.update([], k / hz))
        assert 0.4 < k / hz - last <= 0.4 + 1.0 / hz


def _reversal_relearned_s(params: KalmanParams, hz: float, seed: int) -> float:
    """A walker at 1.3 m/s reverses at 1.5 s (3 cm noise): seconds until the one track's velocity is within
    0.3 m/s of the new one."""
    rng = np.random.default_rng(seed)
    tr, v = KalmanTracker(params), 1.3
    for k in range(int(3.0 * hz)):
        t = k / hz
        x = v * t if t <= 1.5 else v * (3.0 - t)
        (track,) = tr.update([tok(x + rng.normal(0.0, 0.03), rng.normal(0.0, 0.03), t)], t)
        if t > 1.5 and abs(track.velocity[0] + v) < 0.3:
            return t - 1.5
    return math.inf


def test_a_reversal_at_30_hz_is_relearned_within_a_few_frames_not_half_a_second():
    """One frame of a 30 Hz camera shows a reversal as 0.09 m, within noise: without the manoeuvre's floor in
    time (manoeuvre_min_s) the filter read it as noise and took a median 0.37 s (seeds 0-19) to follow."""
    relearned = [_reversal_relearned_s(KalmanParams(), 30.0, seed) for seed in range(20)]
    assert float(np.median(relearned)) <= 0.15, relearned
    without = [_reversal_relearned_s(KalmanParams(manoeuvre_min_s=0.0), 30.0, seed) for seed in range(20)]
    assert float(np.median(without)) >= 0.25, without   # what the floor is for (the benchmark's swaps)


def test_tentative_track_dies_on_its_first_miss_and_coast_time_limits_a_lost_one():
    tr = KalmanTracker(KalmanParams(confirm_s=0.2, max_coast_s=0.5))
    tr.update([tok(0.0, 0.0, 0.0)], 0.0)
    assert tr.update([], 0.1) == []
    for k in range(3):
        tr.update([tok(0.0, 0.0, 1.0 + 0.1 * k)], 1.0 + 0.1 * k)
    assert len(tr.update([], 1.6)) == 1
    assert tr.update([], 1.8) == []                               # 0.6 s without a measurement > 0.5 s


def test_confirmed_track_reacquired_after_a_miss_keeps_its_id():
    tr = KalmanTracker()
    for k in range(5):
        tr.update([tok(0.1 * k, 0.0, 0.1 * k)], 0.1 * k)
    (tid,) = tr.assignment
    tr.update([], 0.5)
    (back,) = tr.update([tok(0.6, 0.0, 0.6)], 0.6)
    assert back.id == tid and back.state is TrackState.CONFIRMED and back.misses == 0


def test_class_and_histogram_keep_unlike_tokens_apart():
    tr = KalmanTracker(KalmanParams(max_hist_diff=40))
    for k in range(4):
        tr.update([tok(0.1 * k, 0.0, 0.1 * k)], 0.1 * k)
    (person,) = tr.assignment
    tr.update([tok(0.4, 0.0, 0.4, cls="dog")], 0.4)
    assert tr.assignment[0] != person
    tr.update([tok(0.5, 0.0, 0.5, hist=200)], 0.5)
    assert tr.assignment[0] != person
    tr.update([tok(0.6, 0.0, 0.6, cls="Person", hist=120)], 0.6)   # same class key, close histogram
    assert tr.assignment[0] == person


def test_static_classes_are_tracked_but_flagged_and_coco_names_map():
    tr = KalmanTracker()
    tracks = tr.update([tok(1, 0, 0, cls="cup"), tok(3, 0, 0, cls="motorcycle"), tok(5, 0, 0, cls="dog")], 0.0)
    flags = {t.class_name: (t.dynamic, t.alive) for t in tracks}
    assert flags == {"cup": (False, False), "motorcycle": (True, False), "dog": (True, True)}


def test_ids_come_from_the_injected_generator_and_survive_reset():
    ids = itertools.count(100)
    tr = make_tracker("kalman", ids=ids.__next__)
    assert [t.id for t in tr.update([tok(0, 0, 0), tok(5, 0, 0)], 0.0)] == [100, 101]
    tr.reset()
    assert tr.update([tok(0, 0, 1.0)], 1.0)[0].id == 102


def test_tokens_without_position_are_not_tracked_and_clock_backwards_is_an_error():
    tr = KalmanTracker()
    no_depth = Token("person", 0.9, BOX, 0.0)
    assert tr.update([no_depth, tok(1, 1, 0)], 0.0)[0].position == (1.0, 1.0)
    assert tr.assignment[0] is None and tr.assignment[1] is not None
    with pytest.raises(ValueError, match="backwards"):
        tr.update([], -1.0)
    with pytest.raises(ValueError, match="unknown tracker"):
        make_tracker("magic")
    with pytest.raises(ValueError, match="gate_chi2"):
        KalmanParams(gate_chi2=0.0)


def test_default_cv_motion_model_reports_zero_acceleration():
    # What README says: the default `cv` motion model has no acceleration state, so acceleration is reported
    # as zero even for an accelerating walker; only `singer` (below) estimates it.
    assert KalmanParams().motion_model == "cv"
    tr = KalmanTracker(KalmanParams(measurement_sigma_m=0.01))
    for k in range(40):
        t = 0.1 * k
        (track,) = tr.update([tok(0.0, 1.0 * t + 0.25 * t * t, t)], t)
    assert track.speed_mps > 1.5 and track.accel == (0.0, 0.0) and track.accel_mps2 == 0.0


def test_kalman_velocity_heading_and_singer_acceleration_come_from_the_filter():
    tr = KalmanTracker(KalmanParams(motion_model="singer", accel_damping_s=5.0, measurement_sigma_m=0.01))
    for k in range(40):       # accelerating along +y at 0.5 m/s^2 from 1 m/s
        t = 0.1 * k
        (track,) = tr.update([tok(0.0, 1.0 * t + 0.25 * t * t, t)], t)
    assert track.heading_rad == pytest.approx(math.pi / 2, abs=0.02)
    assert track.speed_mps == pytest.approx(1.0 + 0.5 * 3.9, abs=0.1)
    assert track.accel_mps2 == pytest.approx(0.5, abs=0.2)



@pytest.mark.parametrize("model", ["cv", "singer"])
def test_the_stacked_filters_are_filterpys_kalman_filter_track_by_track(model):
    # The tracker runs all tracks' filters as stacked arrays; each must be exactly the filterpy KalmanFilter
    # that one track would have, through uneven frame gaps and missed frames (predict only).
    from filterpy.kalman import KalmanFilter
    from perception.tracking import MotionModel

    params = KalmanParams(motion_model=model, measurement_sigma_m=0.04)
    tracker, motion = KalmanTracker(params), MotionModel(params)
    rng = np.random.default_rng(3)
    starts = [(0.0, 0.0, 1.0, 0.2), (4.0, 3.0, -0.5, 0.8), (-3.0, 5.0, 0.0, -1.2)]   # x, y, vx, vy: far apart
    reference, ids, t_prev = [], {}, None
    t = 0.0
    for k in range(60):
        t += rng.choice([0.05, 0.1, 0.2])
        seen = [i for i in range(3) if not (k > 5 and rng.random() < 0.2)]          # misses after start-up
        truth = [(x + vx * t, y + vy * t) for x, y, vx, vy in starts]
        z = {i: np.array(truth[i]) + rng.normal(0.0, 0.04, 2) for i in seen}
        tracks = by_id(tracker.update([tok(*z[i], t) for i in seen], t))
        for c, i in enumerate(seen):
            ids.setdefault(i, tracker.assignment[c])
        if k == 0:
            for i in range(3):
                kf = KalmanFilter(dim_x=params.dim_x, dim_z=2)
                kf.x = np.zeros((params.dim_x, 1))           # filterpy's column vector
                kf.x[:2, 0] = z[i]
                kf.P = np.diag([0.04 ** 2] * 2 + [params.initial_speed_sigma_mps ** 2] * 2
                               + [params.initial_accel_sigma_mps2 ** 2] * (params.dim_x - 4))
                kf.H, kf.R = np.eye(2, params.dim_x), np.eye(2) * 0.04 ** 2
                reference.append(kf)
        else:
            for i, kf in enumerate(reference):
                F, Q = motion.matrices(t - t_prev)
                kf.predict(F=F, Q=Q)
                if i in z:
                    kf.update(z[i])
        t_prev = t
        for i, kf in enumerate(reference):
            track = tracks[ids[i]]
            assert track.position == pytest.approx(tuple(kf.x[:2, 0]), abs=1e-9)
            assert track.filter_velocity == pytest.approx(tuple(kf.x[2:4, 0]), abs=1e-9)
            assert track.covariance == pytest.approx(tuple(kf.P[:2, :2].ravel()), abs=1e-12)
    assert len(tracks) == 3 and all(t.state is TrackState.CONFIRMED or t.state is TrackState.LOST
                                    for t in tracks.values())

# --- the papers' tracker ---------------------------------------------------------------------------

def test_paper_tracker_differences_the_matched_pair():
    pt = PaperTracker(PaperParams(max_distance_m=0.7, min_distance_m=0.035))
    (first,) = pt.update([tok(0.0, 0.0, 0.0)], 0.0)
    assert first.state is TrackState.TENTATIVE and first.speed_mps == 0.0
    (second,) = pt.update([tok(0.3, 0.4, 0.5)], 0.5)                 # 0.5 m in 0.5 s
    assert second.id == first.id and second.state is TrackState.CONFIRMED
    assert second.speed_mps == pytest.approx(1.0)
    assert second.heading_rad == pytest.approx(math.atan2(0.4, 0.3))
    assert second.accel_mps2 == 0.0                                  # only one speed so far
    (third,) = pt.update([tok(0.6, 0.8, 1.0)], 1.0)
    assert third.accel_mps2 == pytest.approx(0.0)
    (fourth,) = pt.update([tok(0.9, 1.2, 1.25)], 1.25)               # now 2 m/s: (2 - 1) / 0.25
    assert fourth.accel_mps2 == pytest.approx(4.0) and fourth.id == first.id


def test_paper_tracker_gates_jitter_static_classes_and_gaps():
    pt = PaperTracker(PaperParams(max_distance_m=0.7, min_distance_m=0.035, max_gap_s=0.6))
    pt.update([tok(0.0, 0.0, 0.0), tok(5.0, 0.0, 0.0, cls="cup")], 0.0)
    jitter, cup = pt.update([tok(0.01, 0.0, 0.1), tok(5.1, 0.0, 0.1, cls="cup")], 0.1)
    assert jitter.state is TrackState.TENTATIVE                     # below the 0.035 m jitter floor
    assert cup.state is TrackState.TENTATIVE and not cup.dynamic     # static classes never match
    (late,) = pt.update([tok(0.3, 0.0, 1.0)], 1.0)                   # 0.9 s gap > max_gap_s
    assert late.state is TrackState.TENTATIVE


def test_paper_mode_stops_for_a_person_standing_ahead_whom_it_sees_without_speed():
    """A person standing 0.9 m ahead of a robot driving at 0.5 m/s: the papers' tracker gives it no speed
    (jitter below the 0.035 m floor), yet the papers predict every dynamic object; at zero speed (eq. 9) the
    1 s horizon has the robot 0.4 m from it, inside 0.5 m: stop, on the first frame and every one after."""
    from policies.paper import PaperPolicy, PaperRuleParams

    params = PipelineParams(tracker=TrackerParams(kind="paper"), prediction={"kind": "paper"},
                            collision=CollisionParams(threshold_m=0.5, alive_threshold_m=0.5))
    pipe = Pipeline.build(params)
    policy = PaperPolicy(PaperRuleParams(closest_approach=False), 0.5)   # the papers' method only
    rng = np.random.default_rng(3)
    for k in range(8):
        t = k / 15.0
        robot = RobotState(0.0, 0.0, 0.0, v_mps=0.5, stamp_s=t)
        frame = pipe.step([tok(0.9 + rng.normal(0, 0.005), rng.normal(0, 0.005), t)], t, robot)
        (track,) = frame.tracks
        assert track.state is TrackState.TENTATIVE and track.speed_mps == 0.0
        (fc,) = frame.forecasts
        one_s = next(p for p in fc.predictions if p.horizon_s == 1.0)
        assert one_s.position == pytest.approx(track.position) and one_s.collision
        assert policy.decide(frame.tracks, frame.forecasts, robot).action.value == "stop"
    # the default (Kalman) tracker still forecasts no tentative track: its first sighting is unconfirmed
    first = Pipeline.build(PipelineParams()).step([tok(0.9, 0.0, 0.0)], 0.0, RobotState(0.0, 0.0, 0.0, 0.5))
    assert first.tracks[0].state is TrackState.TENTATIVE and first.forecasts == ()


def test_paper_tracker_gates_and_differences_in_3d_as_the_papers_write():
    # both papers: "the Euclidean distance between P_t[x, y, z]". 0.6 m apart on the ground but 0.45 m
    # apart in height is 0.75 m in 3-D: beyond I3P's 0.7 m gate, so not the same token
    pt = PaperTracker(PaperParams(max_distance_m=0.7, min_distance_m=0.035))
    pt.update([Token(class_name="person", score=0.9, box=BOX, stamp_s=0.0, position=(0.0, 0.0, 0.0))], 0.0)
    (far,) = pt.update([Token(class_name="person", score=0.9, box=BOX, stamp_s=0.5, position=(0.6, 0.0, 0.45))], 0.5)
    assert far.state is TrackState.TENTATIVE
    # within the gate in 3-D: speed is the 3-D distance / dt (eq. 6), heading stays on the ground
    pt.reset()
    pt.update([Token(class_name="person", score=0.9, box=BOX, stamp_s=0.0, position=(0.0, 0.0, 0.0))], 0.0)
    (near,) = pt.update([Token(class_name="person", score=0.9, box=BOX, stamp_s=0.5, position=(0.3, 0.0, 0.4))], 0.5)
    assert near.state is TrackState.CONFIRMED
    assert near.speed_mps == pytest.approx(1.0) and near.heading_rad == pytest.approx(0.0)
    # a 2-D gate would have missed the first case: the ground distance alone is inside 0.7 m
    assert math.hypot(0.6, 0.0) < 0.7 < math.dist((0.6, 0.0, 0.45), (0.0, 0.0, 0.0))


def test_paper_tracker_greedy_double_match_keeps_ids_unique():
    pt = PaperTracker()
    pt.update([tok(0.0, 0.0, 0.0)], 0.0)
    a, b = pt.update([tok(0.3, 0.0, 0.1), tok(-0.3, 0.0, 0.1)], 0.1)
    # both current tokens match the one past token (the papers' greedy loop), both get a speed from it
    assert a.state is b.state is TrackState.CONFIRMED
    assert a.speed_mps == pytest.approx(3.0) and b.speed_mps == pytest.approx(3.0)
    assert a.id != b.id


# --- REQUIRED (c): invariants, property-based -------------------------------------------------------

frame_strategy = st.lists(
    st.tuples(st.floats(-4, 4), st.floats(-4, 4), st.sampled_from(["person", "dog"]), st.integers(0, 255)),
    max_size=8,
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=st.lists(st.tuples(st.floats(0.05, 0.6), frame_strategy), min_size=2, max_size=12),
       kind=st.sampled_from(["kalman", "paper"]))
def test_no_two_tracks_share_a_token_and_no_track_jumps_beyond_its_gate(frames, kind):
    kalman = KalmanParams(max_gate_m=1.0, confirm_s=0.0, max_hist_diff=60)
    paper = PaperParams(max_distance_m=0.7, min_distance_m=0.0)
    tracker = make_tracker(kind, TrackerParams(kalman=kalman, paper=paper))
    t, prev = 0.0, {}
    for dt, dets in frames:
        t += dt
        tokens = [tok(x, y, t, cls, hist) for x, y, cls, hist in dets]
        tracks = tracker.update(tokens, t)
        ids = [a for a in tracker.assignment if a is not None]
        assert len(ids) == len(set(ids)) == len(tokens)             # one token -> one track, one track -> one token
        assert len({tr.id for tr in tracks}) == len(tracks)
        for token, tid in zip(tokens, tracker.assignment):
            old = prev.get(tid)
            if old is None:
                continue
            # the gate is around where the track was predicted to be (the previous state moved by F)
            if kind == "kalman":
                px, py = old.position[0] + old.velocity[0] * dt, old.position[1] + old.velocity[1] * dt
                assert math.hypot(token.position[0] - px, token.position[1] - py) <= kalman.max_gate_m + 1e-9
            else:
                assert math.dist(token.position[:2], old.position) < paper.max_distance_m
            assert tracker.classes.same_class(token.class_name, old.class_name)
        prev = by_id(tracks)


def test_the_factory_builds_the_configured_chain():
    from supervisor.config import Config, merge
    from supervisor.perception_factory import build_pipeline, pipeline_params

    assert isinstance(build_pipeline(Config()).tracker, KalmanTracker)
    cfg = merge(Config(), {"tracker": {"kind": "paper", "paper": {"max_distance_m": 0.2}},
                           "collision": {"class_thresholds_m": {"dog": 0.9}}})
    pipe = build_pipeline(cfg)
    assert isinstance(pipe.tracker, PaperTracker) and pipe.tracker.params.max_distance_m == 0.2
    assert pipeline_params(cfg).collision.threshold_for("dog", alive=True) == 0.9

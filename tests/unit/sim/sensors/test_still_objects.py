"""Still objects under realistic sensor noise (SPEC 3.1): the tracker's still-or-moving test.

The sim's token sensor (depth sigma 0.01 + 0.0025 z^2 m, box jitter, surface bias, 95 % detection,
false positives) observes a static chair from a robot that drives past it at 0.5 m/s, and one that
drives a 1 m circle (0.5 m/s, 0.5 rad/s). Through the default pipeline the chair reads < 0.1 m/s and
is never forecast to collide; the raw filter velocity, which the same frames give without the test,
reads well above that (the defect the test fixes).
"""
import dataclasses
import math

import numpy as np
import pytest

from perception.egomotion import CameraExtrinsic
from perception.pipeline import Pipeline, PipelineParams
from perception.prediction import make_predictor
from perception.tracking import KalmanParams, KalmanTracker, TrackerParams
from perception.types import Box, OdomSample, RobotState, Token, Track, TrackState
from sim.sensors.token_sensor import CameraMount, SensorNoise, TokenSensor
from sim.world.actors import StaticObject
from sim.world.world import RobotTruth

CAMERA_HZ = 15.0


def _straight(t: float) -> tuple[float, float, float, float, float]:
    return 0.5 * t, 0.0, 0.0, 0.5, 0.0


def _circle(t: float) -> tuple[float, float, float, float, float]:
    """Left turn on a 1 m circle round (0, 1) from the origin, heading +x."""
    yaw = 0.5 * t
    return math.sin(yaw), 1.0 - math.cos(yaw), yaw, 0.5, 0.5


CASES = {
    # a chair 0.9 m to the right of a straight path (0.4 m clear of the 0.5 m collision threshold)
    "straight": (_straight, (4.0, -0.9), 9.0),
    # a chair 1.2 m outside the robot's circle, in view for the first ~95 deg of the turn
    "turning": (_circle, (2.2 * math.sin(math.radians(120)), 1.0 - 2.2 * math.cos(math.radians(120))), 6.0),
}


def _drive(case: str, seed: int, params: PipelineParams):
    """The chair's confirmed-track speeds, the raw filter speeds, and every forecast of it."""
    motion, chair_xy, duration_s = CASES[case]
    mount = CameraMount()
    sensor = TokenSensor(mount, SensorNoise(), np.random.default_rng(seed))
    ext = CameraExtrinsic(mount.translation_m, mount.rpy_rad)
    chair = StaticObject("chair", "chair", chair_xy).state_at(0.0)
    pipe = Pipeline.build(params)
    speeds, raw, forecasts, seen = [], [], [], 0
    for k in range(int(duration_s * CAMERA_HZ)):
        t = k / CAMERA_HZ
        x, y, yaw, v, w = motion(t)
        truth = RobotTruth(t, x, y, yaw, v, w)
        odom = OdomSample(t, x, y, yaw, v, w)
        robot = RobotState(x, y, yaw, v, w, t)
        tokens = sensor.observe(truth, odom, [chair], t)
        # the pipeline's own camera -> odom step (what sim.stack does through egomotion)
        tokens = [dataclasses.replace(tok, position=tuple(float(c) for c in ext.optical_to_odom([tok.position_cam],
                                                                                                robot)[0]))
                  for tok in tokens]
        frame = pipe.step(tokens, t, robot)
        ids = {tr.id for tr in frame.tracks if tr.class_name == "chair" and tr.state is TrackState.CONFIRMED
               and tr.hits >= 5 and math.dist(tr.position, chair_xy) < 0.5}
        seen += bool(ids)
        for tr in frame.tracks:
            if tr.id in ids:
                speeds.append(tr.speed_mps)
                raw.append(math.hypot(*tr.filter_velocity))
        forecasts.extend(fc for fc in frame.forecasts if fc.track_id in ids)
    return np.array(speeds), np.array(raw), forecasts, seen


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_static_chair_reads_still_under_sensor_noise_from_a_moving_robot(case, seed):
    speeds, raw, forecasts, seen = _drive(case, seed, PipelineParams())
    assert seen > 20 and len(forecasts) > 20                     # it was really tracked and forecast
    assert speeds.max() < 0.1, f"chair reads {speeds.max():.3f} m/s"
    assert not any(fc.collision for fc in forecasts), "a chair beside the path was forecast to collide"
    # the test can fail: the filter's raw velocity on the same frames is the phantom motion
    assert raw.max() > 0.1


def test_without_the_still_test_the_same_frames_give_phantom_speeds():
    off = PipelineParams(tracker=TrackerParams(kalman=KalmanParams(motion_chi2=0.0, motion_min_speed_mps=0.0)))
    speeds = np.concatenate([_drive("straight", seed, off)[0] for seed in (0, 1, 2)])
    assert speeds.max() > 0.15 and np.percentile(speeds, 90) > 0.08


def tok(x, y, t, cam_z=None):
    return Token("person", 0.9, Box(10, 10, 4, 8), t, None if cam_z is None else (0.0, 0.0, cam_z), (x, y, 0.0))


def test_a_walker_is_moving_within_a_few_frames_and_a_still_track_predicts_in_place():
    rng = np.random.default_rng(4)
    tr = KalmanTracker()
    moving_at = None
    for k in range(30):            # 15 Hz, 1 m/s, 3 cm noise
        t = k / 15
        (track,) = tr.update([tok(t + rng.normal(0, 0.03), rng.normal(0, 0.03), t, cam_z=3.0)], t)
        if track.moving and moving_at is None:
            moving_at = k
    assert moving_at is not None and moving_at <= 6
    assert track.moving and track.speed_mps == pytest.approx(1.0, abs=0.25)
    assert track.velocity == track.filter_velocity
    still = Track(1, "chair", True, False, TrackState.CONFIRMED, (2.0, 0.0), (0.0, 0.0), (0.0, 0.0),
                  (0.01, 0.0, 0.0, 0.01), 9, 0, 1.0, 0.0, moving=False, filter_velocity=(0.2, 0.1))
    for kind in ("cv", "paper", "damped", "adaptive"):
        pos, sigma = make_predictor(kind).predict_many([still], [0.0, 1.0, 5.0])
        assert pos[0] == pytest.approx(np.array([[2.0, 0.0]] * 3))
        assert sigma[0] == pytest.approx([0.1, 0.1, 0.1])      # position uncertainty only


def _moving_share(params: KalmanParams, seed: int) -> tuple[int, float]:
    """A 0.4 m/s walker at 5 cm noise, 15 Hz, 8 s: first moving frame, share of moving frames after it."""
    rng = np.random.default_rng(seed)
    tr = KalmanTracker(params)
    states = []
    for k in range(120):
        t = k / 15
        (track,) = tr.update([tok(rng.normal(0, 0.05), 0.4 * t + rng.normal(0, 0.05), t, cam_z=3.0)], t)
        states.append(track.moving)
    first = states.index(True)
    return first, float(np.mean(states[first:]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_slow_walker_stays_moving_once_detected(seed):
    """Hysteresis: 0.4 m/s sits near the entry threshold; once moving it rarely drops back."""
    first, share = _moving_share(KalmanParams(), seed)
    assert first < 15 and share > 0.93
    # the test can fail: with no hysteresis (hold level = entry level) it flickers
    assert _moving_share(KalmanParams(motion_hold_chi2=KalmanParams().motion_chi2), seed)[1] < 0.9


def test_stereo_measurement_noise_grows_with_depth_and_bad_values_are_rejected():
    p = KalmanParams(measurement_model="stereo")
    near, far = p.measurement_var(tok(0, 0, 0, cam_z=1.0)), p.measurement_var(tok(0, 0, 0, cam_z=5.0))
    assert math.sqrt(near) == pytest.approx(0.01 + 0.006, abs=1e-9)        # bearing term wins at 1 m
    assert math.sqrt(far) == pytest.approx(0.01 + 0.0025 * 25, abs=1e-9)   # depth term wins at 5 m
    assert p.measurement_var(tok(0, 0, 0)) == pytest.approx(0.05 ** 2)     # no camera point: fixed sigma
    assert KalmanParams().measurement_var(tok(0, 0, 0, cam_z=5.0)) == pytest.approx(0.05 ** 2)
    # the stereo tracker still tracks and gates per token (R differs per token)
    tr = KalmanTracker(p)
    for k in range(10):
        tr.update([tok(0.1 * k, 0.0, 0.1 * k, cam_z=2.0), tok(0.1 * k, 3.0, 0.1 * k, cam_z=5.5)], 0.1 * k)
    assert len(set(tr.assignment)) == 2 and all(t.hits == 10 for t in tr.update([], 1.0))
    with pytest.raises(ValueError, match="measurement_model"):
        KalmanParams(measurement_model="sonar")
    with pytest.raises(ValueError, match="motion_chi2"):
        KalmanParams(motion_chi2=-1.0)


def test_replayed_annotations_keep_the_filter_velocity_unless_asked():
    """Tokens without a camera point have no sensor noise model: tested only under motion_test 'all'."""
    def last(params):
        tr = KalmanTracker(params)
        for k in range(12):           # 2.5 Hz annotations of a 0.3 m/s walker
            (track,) = tr.update([tok(0.3 * 0.4 * k, 0.0, 0.4 * k)], 0.4 * k)
        return track

    default, tested = last(KalmanParams()), last(KalmanParams(motion_test="all"))
    assert default.moving and default.velocity == default.filter_velocity and default.speed_mps > 0.25
    assert not tested.moving and tested.velocity == (0.0, 0.0) and tested.filter_velocity == default.velocity


# --- through the real stack (sim.stack: egomotion -> pipeline -> supervisor service) ------------------

def _stack_run(name, seed, tmp_path):
    from sim.bench import metrics
    from sim.runner import RunConfig, run
    from sim.stack import StackSupervisor
    from sim.world import scenarios
    from supervisor.config import Config

    sup = StackSupervisor(Config(), tmp_path / f"{name}_{seed}.sqlite")
    speeds = []
    original = sup.pipeline.step

    def step(tokens, stamp_s, robot):
        frame = original(tokens, stamp_s, robot)
        speeds.extend((t.class_name, t.speed_mps) for t in frame.tracks
                      if t.hits >= 5 and t.state is TrackState.CONFIRMED)
        return frame

    sup.pipeline.step = step
    try:
        log = run(scenarios.get(name), sup, RunConfig(seed=seed, mount=sup.mount()))   # default sensor noise
    finally:
        sup.close()
    return sup, metrics.summarize(log), speeds


def test_the_default_stack_drives_past_a_static_chair_under_sensor_noise(tmp_path):
    """static_objects, seed 0, realistic noise: before the still test this logged 6 chair episodes and
    6 unnecessary stops (a 1 m stop circle: 12)."""
    sup, m, speeds = _stack_run("static_objects", 0, tmp_path)
    chair = [s for c, s in speeds if c == "chair"]
    assert len(chair) > 50 and max(chair) < 0.1
    assert m.collisions == 0 and m.stop_count == 0 and m.time_to_finish_s is not None
    assert not sup.history.query(kind="collision")


def test_the_default_stack_does_not_stop_for_a_person_standing_beside_the_path(tmp_path):
    """standing_near_path, seed 0: 12 unnecessary stops before the still test (a 1 m stop circle: 2)."""
    sup, m, speeds = _stack_run("standing_near_path", 0, tmp_path)
    person = np.array([s for c, s in speeds if c == "person"])
    assert len(person) > 50 and np.median(person) < 0.05
    assert m.collisions == 0 and m.stop_count == 0
    assert not sup.history.query(kind="collision")


def test_the_verdict_and_the_raw_velocity_round_trip_through_json():
    import json

    from perception import codec

    still = Track(3, "chair", True, False, TrackState.CONFIRMED, (2.0, 0.0), (0.0, 0.0), (0.0, 0.0),
                  (0.01, 0.0, 0.0, 0.01), 9, 0, 1.0, 0.0, moving=False, filter_velocity=(0.2, -0.1))
    back = codec.decode_track(json.loads(json.dumps(codec.encode(still))))
    assert back == still and not back.moving and back.filter_velocity == (0.2, -0.1)
    old = codec.encode(still)
    del old["moving"], old["filter_velocity"]                   # a message from before the fields existed
    assert codec.decode_track(old).moving and codec.decode_track(old).filter_velocity is None
    with pytest.raises(ValueError):
        codec.decode_track({**codec.encode(still), "filter_velocity": [float("nan"), 0.0]})

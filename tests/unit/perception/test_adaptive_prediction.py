"""The adaptive predictor: it learns the velocity window, the damping and the uncertainty from matured predictions."""
import math

import numpy as np
import pytest

from perception.adaptive_prediction import AdaptivePredictor, _blend_weights
from perception.adaptive_prediction import AdaptiveParams
from perception.prediction import PredictionParams, make_predictor
from perception.types import Track, TrackState


def _track(tid, xy, stamp, v=(0.0, 0.0), moving=True, measured=None):
    return Track(id=tid, class_name="person", dynamic=True, alive=True, state=TrackState.CONFIRMED,
                 position=tuple(xy), velocity=tuple(v), accel=(0.0, 0.0), covariance=(0.01, 0.0, 0.0, 0.01),
                 hits=5, misses=0, age_s=1.0, last_stamp_s=stamp, moving=moving,
                 measured=tuple(measured) if measured is not None else tuple(xy))


def _scene(pred, rate_hz, duration_s, walkers, noise_m, rng, path=None, t0=0.0):
    """Walkers in parallel lanes at 1 m/s (or along ``path(i, t)``), measured with Gaussian noise; every frame
    observed. Returns the last frame's tracks and the errors of 1 s / 5 s predictions made along the way."""
    dt = 1.0 / rate_hz
    n = int(duration_s * rate_hz)
    path = path or (lambda i, t: (t - 0.0, 2.0 * i))
    tracks = []
    for k in range(n):
        t = t0 + k * dt
        tracks = []
        for i in range(walkers):
            x, y = path(i, t)
            z = (x + rng.normal(0, noise_m), y + rng.normal(0, noise_m))
            tracks.append(_track(i + 1, z, t, measured=z))
        pred.observe(tracks, t)
    return tracks


def test_smooth_straight_walkers_are_predicted_exactly_from_the_first_frames():
    pred = make_predictor("adaptive", PredictionParams())
    rng = np.random.default_rng(0)
    tracks = _scene(pred, 2.5, 4.0, 2, 0.0, rng)
    pos, sigma = pred.predict_many(tracks, [0.0, 1.0, 5.0], tracks[0].last_stamp_s)
    t = tracks[0].last_stamp_s
    for i in range(2):
        assert pos[i, :, 0] == pytest.approx([t, t + 1.0, t + 5.0], abs=1e-9)
        assert pos[i, :, 1] == pytest.approx([2.0 * i] * 3, abs=1e-9)
    assert np.all(np.diff(sigma[0]) > 0)                      # the uncertainty grows with the horizon


def test_noisy_measurements_teach_a_longer_window_and_beat_the_last_step():
    pred = make_predictor("adaptive", PredictionParams())
    rng = np.random.default_rng(1)
    assert [w for _, w, _ in pred.choice] == [0.4, 0.4, 0.4]         # the prior before any evidence
    _scene(pred, 10.0, 60.0, 6, 0.08, rng)
    windows = [w for _, w, _ in pred.choice]
    assert all(w >= 0.8 for w in windows), pred.choice
    # fresh noisy frames: the learned 1 s prediction against the truth, next to the last step's
    errs, cv_errs, last = [], [], None
    for k in range(200):
        t = 60.0 + k * 0.1
        z = (t + rng.normal(0, 0.08), rng.normal(0, 0.08))
        tracks = [_track(1, z, t, measured=z)]
        pred.observe(tracks, t)
        pos, _ = pred.predict_many(tracks, [1.0], t)
        errs.append(np.hypot(pos[0, 0, 0] - (t + 1.0), pos[0, 0, 1]))
        if last is not None:
            cv = np.add(z, np.subtract(z, last) / 0.1 * 1.0)
            cv_errs.append(np.hypot(cv[0] - (t + 1.0), cv[1]))
        last = z
    assert np.mean(errs) < 0.3 * np.mean(cv_errs)


def test_walkers_that_slow_down_teach_damping_and_straight_ones_do_not():
    def slowing(i, t):                       # 1.2 m/s easing to a stop over ~4 s, then a new walker every 8 s
        tau, phase = 4.0, t % 8.0
        return (1.2 * tau * (1.0 - math.exp(-phase / tau)) + 20.0 * (t // 8.0), 2.0 * i)

    slow = make_predictor("adaptive", PredictionParams())
    _scene(slow, 10.0, 240.0, 4, 0.0, np.random.default_rng(2), path=slowing)
    straight = make_predictor("adaptive", PredictionParams())
    _scene(straight, 10.0, 240.0, 4, 0.0, np.random.default_rng(3))
    assert slow.choice[-1][2] < 1.0                            # 5 s: the velocity is shrunk
    assert straight.choice[-1][2] == 1.0 and straight.choice[0][2] == 1.0


def test_two_sigma_circle_holds_about_the_nominal_share_of_new_errors():
    pred = make_predictor("adaptive", PredictionParams())
    rng = np.random.default_rng(4)

    def wander(i, t):                        # gently curving walkers, so errors grow with the horizon
        return (t + 0.5 * math.sin(0.3 * t + i), 2.0 * i + 0.8 * math.sin(0.2 * t + 2 * i))

    _scene(pred, 10.0, 120.0, 6, 0.05, rng, path=wander)
    inside, total = 0, 0
    for k in range(0, 600, 5):               # predictions from t, checked against what is measured at t + 3 s
        t = 120.0 + k * 0.1
        tracks = [_track(i + 1, z, t, measured=z) for i in range(6)
                  for z in [tuple(np.add(wander(i, t), rng.normal(0, 0.05, 2)))]]
        pred.observe(tracks, t)
        pos, sigma = pred.predict_many(tracks, [3.0], t)
        for i in range(6):
            truth = np.add(wander(i, t + 3.0), rng.normal(0, 0.05, 2))
            inside += np.hypot(*(pos[i, 0] - truth)) <= 2 * sigma[i, 0]
            total += 1
    assert 0.75 <= inside / total <= 0.97


def test_a_still_track_stays_and_a_coasted_frame_predicts_from_the_last_measurement():
    pred = make_predictor("adaptive", PredictionParams())
    tracks = _scene(pred, 10.0, 3.0, 1, 0.0, np.random.default_rng(5))
    t = tracks[0].last_stamp_s
    still = _track(1, tracks[0].position, t, moving=False)
    pos, _ = pred.predict_many([still], [0.0, 5.0], t)
    assert pos[0, 1] == pytest.approx(tracks[0].position)
    now, later = pred.predict_many(tracks, [1.0], t)[0], pred.predict_many(tracks, [1.0], t + 0.5)[0]
    assert later[0, 0, 0] - now[0, 0, 0] == pytest.approx(0.5, abs=1e-9)   # 1 m/s walker, 0.5 s later


def test_an_unseen_track_falls_back_to_its_own_velocity_and_reset_forgets():
    pred = make_predictor("adaptive", PredictionParams())
    tr = _track(7, (1.0, 2.0), 10.0, v=(0.5, 0.0))
    pos, _ = pred.predict_many([tr], [2.0])
    assert pos[0, 0] == pytest.approx((2.0, 2.0))
    _scene(pred, 10.0, 60.0, 6, 0.08, np.random.default_rng(6))
    assert pred.choice[0][1] != 0.4
    pred.reset()
    assert [w for _, w, _ in pred.choice] == [0.4, 0.4, 0.4]


def test_between_horizons_the_lines_blend_linearly():
    w = _blend_weights(np.array([1.0, 3.0, 5.0]), np.array([0.0, 1.0, 2.0, 3.0, 4.5, 9.0]))
    assert w.tolist() == [[1, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.25, 0.75], [0, 0, 1]]


@pytest.mark.parametrize("bad", [{"shrinks": [0.9, 1.0]}, {"windows_s": [-0.1]}, {"confidence_z": -1},
                                 {"shrinks": []}, {"min_gain": float("nan")}])
def test_bad_constants_are_refused(bad):
    with pytest.raises(ValueError):
        AdaptiveParams(**bad)


def test_the_forecaster_feeds_it_each_frame():
    from perception.pipeline import PipelineParams

    forecaster = PipelineParams().make_forecaster()
    assert isinstance(forecaster.predictor, AdaptivePredictor)  # the default
    from perception.types import RobotState
    for k in range(30):
        t = k * 0.1
        forecaster.forecast([_track(1, (5.0 - t, 0.0), t)], RobotState(0.0, 0.0, 0.0, stamp_s=t), t)
    hist = forecaster.predictor._tracks[1]
    assert len(hist.t) == 30 or hist.t[-1] == pytest.approx(2.9)
    forecaster.reset()
    assert not forecaster.predictor._tracks

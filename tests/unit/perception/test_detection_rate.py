"""The detector's rate cap: which frames are detected, which are coasted, and what a coasted frame holds."""
import math

import numpy as np
import pytest

from perception.detection_rate import DetectionRate
from perception.pipeline import Pipeline, PipelineParams
from perception.types import Box, RobotState, Token
from supervisor import config, perception_factory
from tests.unit.perception.test_frame_processor import K, BrokenDetector, RedBlobDetector, odom, person_frame


def processor(detector, max_rate_hz=None):
    cfg = config.Config() if max_rate_hz is None else config.merge(config.Config(),
                                                                   {"detector": {"max_rate_hz": max_rate_hz}})
    return perception_factory.build_frame_processor(cfg, detector)


def detected_stamps(rate: DetectionRate, stamps):
    out = []
    for s in stamps:
        if rate.due(s):
            rate.detected(s)
            out.append(s)
    return out


def test_a_30hz_camera_capped_at_15hz_is_detected_on_every_other_frame():
    stamps = [10.0 + k / 30.0 for k in range(300)]
    got = detected_stamps(DetectionRate(15.0), stamps)
    assert got == stamps[::2]


def test_a_camera_at_the_cap_with_jitter_is_detected_on_every_frame():
    rng = np.random.default_rng(0)
    stamps = np.cumsum(1 / 15.0 + rng.uniform(-0.004, 0.004, 300)).tolist()
    assert detected_stamps(DetectionRate(15.0), stamps) == stamps


@pytest.mark.parametrize("camera_hz", [20.0, 25.0, 30.0, 60.0])
def test_the_average_rate_never_exceeds_the_cap_and_no_gap_is_longer_than_a_period_and_a_frame(camera_hz):
    stamps = [k / camera_hz for k in range(int(10 * camera_hz))]
    got = detected_stamps(DetectionRate(15.0), stamps)
    span = stamps[-1] - stamps[0]
    assert len(got) <= 15.0 * span + 2            # due times step a period apart: the cap, give or take the ends
    assert len(got) >= 15.0 * span * 0.8
    assert max(np.diff(got)) <= 1 / 15.0 + 1 / camera_hz + 1e-9


def test_zero_detects_every_frame_and_a_failed_detection_leaves_the_next_frame_due():
    everything = DetectionRate(0.0)
    assert all(everything.due(k / 30.0) for k in range(10))
    rate = DetectionRate(15.0)
    rate.detected(0.0)
    assert not rate.due(1 / 30.0)
    rate.reset()
    assert rate.due(1 / 30.0)
    # a due frame whose detection failed (detected() not called): the next frame is still due
    rate.detected(1.0)
    assert rate.due(1.0 + 2 / 30.0) and rate.due(1.0 + 3 / 30.0)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_a_bad_cap_is_refused(bad):
    with pytest.raises(ValueError, match="max_rate_hz"):
        DetectionRate(bad)


def person_token(x, y, stamp_s):
    return Token(class_name="person", score=0.9, box=Box(320, 240, 50, 150), stamp_s=stamp_s,
                 position_cam=None, position=(x, y, 0.9), hist_peak=10)


def test_coasting_moves_the_tracks_on_at_their_velocity_and_leaves_the_tracker_alone():
    pipe = Pipeline.build(PipelineParams())
    robot = lambda t: RobotState(x=0.0, y=0.0, yaw=0.0, v_mps=0.0, w_radps=0.0, stamp_s=t)
    with pytest.raises(ValueError, match="step first"):
        pipe.coast(0.0, robot(0.0))
    frame = None
    for k in range(20):                       # walks -x at 1 m/s, detected at 15 Hz
        t = k / 15.0
        frame = pipe.step([person_token(6.0 - t, 0.0, t)], t, robot(t))
    (tr,) = frame.tracks
    assert tr.speed_mps == pytest.approx(1.0, abs=0.1)
    t_last = frame.stamp_s
    coast = pipe.coast(t_last + 1 / 30.0, robot(t_last + 1 / 30.0))
    (moved,) = coast.tracks
    assert not coast.detected and coast.tokens == () and frame.detected
    assert moved.position[0] == pytest.approx(tr.position[0] + tr.velocity[0] / 30.0, abs=1e-9)
    assert moved.last_stamp_s == tr.last_stamp_s and moved.hits == tr.hits and moved.misses == tr.misses
    assert coast.forecasts and coast.forecasts[0].predictions[0].position[0] < frame.forecasts[0].predictions[0].position[0]
    assert set(coast.timings_ms) == {"coast", "prediction"}
    # the tracker goes on from its last measurement: the next detection matches the same track
    t = t_last + 2 / 30.0
    (after,) = pipe.step([person_token(6.0 - t, 0.0, t)], t, robot(t)).tracks
    assert after.id == tr.id and after.hits == tr.hits + 1 and after.misses == 0
    with pytest.raises(ValueError, match="before the last step"):
        pipe.coast(t - 0.01, robot(t - 0.01))
    pipe.reset()                               # forgets the last step: nothing to coast, the next frame is due
    assert pipe.detect_due(t + 1e-3)
    with pytest.raises(ValueError, match="step first"):
        pipe.coast(t + 1e-3, robot(t + 1e-3))


def run_30hz(fp, frames=30, detector_fails_at=()):
    out = []
    for k in range(frames):
        t = 100.0 + k / 30.0
        odom(fp, t)
        odom(fp, t + 1 / 60.0)
        rgb, depth = person_frame(5.0 - 0.5 * (k / 30.0))
        if k in detector_fails_at:
            fp.detector = BrokenDetector()
        out.append(fp.process(rgb, depth, K, t))
        fp.detector = fp.detector if k not in detector_fails_at else RedBlobDetector()
    return out


def test_the_frame_processor_runs_the_detector_on_half_the_frames_of_a_30hz_camera_capped_at_15hz():
    detector = RedBlobDetector()
    fp = processor(detector, 15.0)
    frames = run_30hz(fp, 30)
    assert all(f is not None for f in frames)
    assert detector.calls == 15
    assert [f.detected for f in frames] == [k % 2 == 0 for k in range(30)]
    assert all("total" in f.timings_ms and "detector" in f.timings_ms for f in frames if f.detected)
    assert all("total" not in f.timings_ms and f.tokens == () for f in frames if not f.detected)
    assert all(len(f.tracks) == 1 for f in frames[1:])      # the person is there on coasted frames too


def test_a_failed_detection_is_not_coasted_over_the_next_frame_is_detected():
    fp = processor(RedBlobDetector(), 15.0)
    frames = run_30hz(fp, 8, detector_fails_at={4})
    assert frames[4] is None and fp.detector.calls >= 1
    assert frames[5] is not None and frames[5].detected        # due since frame 4 failed
    assert frames[6].detected and not frames[7].detected       # then the 15 Hz phase goes on


def test_by_default_every_frame_is_detected():
    detector = RedBlobDetector()
    fp = processor(detector)
    frames = run_30hz(fp, 10)
    assert detector.calls == 10 and all(f.detected for f in frames)

"""FrameProcessor: the wiring of detector -> lexical -> egomotion -> tracker -> prediction, and every drop reason.

The wiring tests use a tiny detector that really looks at the image (the bounding box of pure-red pixels is a
"person"), so the box, the depth under it and the odometry all have to line up for the speed to come out
right; one test runs the real YOLOX-Nano model on the astronaut photo.
"""
import math
import os

import numpy as np
import pytest

from perception.egomotion import OdomStatus
from perception.frame_processor import DropReason, FrameProcessor, check_images
from perception.types import Box, Detection, Intrinsics, OdomSample, TrackState
from supervisor import config, perception_factory

W, H = 640, 480
K = Intrinsics(600.0, 600.0, 320.0, 240.0, W, H)
CAM_HEIGHT_M = 0.5          # the default extrinsic: camera 0.5 m above base_link, looking along +x
RED = (255, 0, 0)


class RedBlobDetector:
    """Finds the bounding box of the pure-red pixels and calls it a person (or nothing)."""

    def __init__(self):
        self.calls = 0

    def detect(self, image):
        self.calls += 1
        mask = (image[:, :, 0] == 255) & (image[:, :, 1] == 0) & (image[:, :, 2] == 0)
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            return []
        return [Detection(Box.from_corners(cols.min(), rows.min(), cols.max() + 1, rows.max() + 1), "person", 0.9)]


class BrokenDetector:
    def detect(self, image):
        raise RuntimeError("model exploded")


def person_frame(range_m: float, lateral_m: float = 0.0, height_m: float = 1.7, width_m: float = 0.5):
    """RGB + uint16 mm depth of a red 'person' box standing on the ground ``range_m`` ahead of the camera."""
    rgb = np.full((H, W, 3), 90, np.uint8)
    rgb[::7, :, 1] = 140                                 # some texture
    depth = np.zeros((H, W), np.uint16)                  # holes everywhere but the person
    # optical frame: x right (= -lateral), y down (ground at +CAM_HEIGHT_M), z forward
    u0 = int(round(K.cx + K.fx * (-lateral_m - width_m / 2) / range_m))
    u1 = int(round(K.cx + K.fx * (-lateral_m + width_m / 2) / range_m))
    v0 = int(round(K.cy + K.fy * (CAM_HEIGHT_M - height_m) / range_m))
    v1 = int(round(K.cy + K.fy * CAM_HEIGHT_M / range_m))
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, W), min(v1, H)
    rgb[v0:v1, u0:u1] = RED
    depth[v0:v1, u0:u1] = int(round(range_m * 1000))
    return rgb, depth


def processor(detector=None, **cfg_patch):
    cfg = config.merge(config.Config(), cfg_patch) if cfg_patch else config.Config()
    return perception_factory.build_frame_processor(cfg, detector or RedBlobDetector())


def odom(fp, t_s, x=0.0, y=0.0, yaw=0.0, v=0.0):
    return fp.on_odom(OdomSample(t_s, x, y, yaw, v, 0.0))


def test_person_walking_towards_a_moving_robot_gets_its_ground_speed():
    """Robot drives forward at 0.3 m/s, the person walks towards it at 1.0 m/s: ground speed 1.0 m/s."""
    fp = processor()
    robot_v, person_v, rate_hz = 0.3, 1.0, 15.0
    frame = None
    for k in range(45):
        t = 100.0 + k / rate_hz
        for j in range(2):  # odometry at 30 Hz, covering the frame stamp
            ts = t + j / (2 * rate_hz)
            odom(fp, ts, x=robot_v * (ts - 100.0), v=robot_v)
        person_x = 6.0 - person_v * (t - 100.0)
        rgb, depth = person_frame(person_x - robot_v * (t - 100.0))
        frame = fp.process(rgb, depth, K, t)
        assert frame is not None, fp.last_drop
    assert len(frame.tokens) == 1 and frame.tokens[0].class_name == "person"
    tok = frame.tokens[0]
    assert tok.position[0] == pytest.approx(person_x, abs=0.05)
    assert tok.position[1] == pytest.approx(0.0, abs=0.05)
    (track,) = frame.tracks
    assert track.state is TrackState.CONFIRMED and track.dynamic and track.class_name == "person"
    assert track.speed_mps == pytest.approx(person_v, abs=0.1)
    assert abs(math.cos(track.heading_rad) + 1.0) < 0.05          # heading -x, towards the robot
    (fc,) = frame.forecasts
    assert [p.horizon_s for p in fc.predictions] == [1.0, 3.0, 5.0]
    assert fc.predictions[0].position[0] == pytest.approx(person_x - person_v, abs=0.2)
    assert frame.robot.x == pytest.approx(robot_v * 44 / rate_hz) and frame.robot.v_mps == pytest.approx(robot_v)
    assert set(frame.timings_ms) == {"detector", "lexical", "tracking", "prediction", "total"}
    assert all(v >= 0.0 for v in frame.timings_ms.values())
    assert frame.timings_ms["total"] >= frame.timings_ms["detector"]


def test_no_odometry_then_outside_history_then_recovers():
    fp = processor()
    rgb, depth = person_frame(3.0)
    assert fp.process(rgb, depth, K, 10.0) is None and fp.last_drop.reason is DropReason.NO_ODOMETRY
    assert fp.detector.calls == 0                                    # dropped before the detector runs
    for k in range(31):
        odom(fp, 10.0 + k * 0.1)                                     # history [11.0, 13.0] after trimming
    drop_old = fp.check_stamp(10.5)
    assert drop_old.reason is DropReason.BEFORE_ODOMETRY and "older" in drop_old.detail
    assert fp.process(rgb, depth, K, 10.5) is None and fp.last_drop == drop_old
    assert fp.process(rgb, depth, K, 13.2) is None and fp.last_drop.reason is DropReason.AFTER_ODOMETRY
    assert "newer than the newest odometry" in str(fp.last_drop)
    frame = fp.process(rgb, depth, K, 12.95)                         # no stall: the next good frame goes through
    assert frame is not None and fp.last_drop is None and len(frame.tokens) == 1


@pytest.mark.parametrize("make, match", [
    (lambda rgb, depth: (rgb, depth[:, :-2], K), "colour is 640x480 but depth is 638x480"),
    (lambda rgb, depth: (rgb, depth, Intrinsics(600, 600, 320, 240, 1280, 720)), "camera info is for 1280x720"),
    (lambda rgb, depth: (rgb[:, :, 0], depth, K), "colour must be HxWx3 uint8"),
    (lambda rgb, depth: (rgb, depth.astype(np.int32), K), "depth must be HxW uint16 or float"),
])
def test_size_and_type_mismatches_are_dropped_with_the_sizes(make, match):
    fp = processor()
    odom(fp, 0.0)
    odom(fp, 1.0)
    rgb, depth, k = make(*person_frame(3.0))
    assert check_images(rgb, depth, k) is not None
    assert fp.process(rgb, depth, k, 0.5) is None
    assert fp.last_drop.reason is DropReason.SIZE_MISMATCH and match in fp.last_drop.detail
    assert fp.process(*person_frame(3.0), K, 0.6) is not None


def test_float_metre_depth_is_accepted():
    fp = processor()
    odom(fp, 0.0)
    odom(fp, 1.0)
    rgb, depth = person_frame(2.5)
    frame = fp.process(rgb, depth.astype(np.float32) / 1000.0, K, 0.5)
    assert frame.tokens[0].position_cam[2] == pytest.approx(2.5, abs=1e-3)


def test_out_of_order_frame_is_dropped():
    fp = processor()
    odom(fp, 0.0)
    odom(fp, 1.0)
    rgb, depth = person_frame(3.0)
    assert fp.process(rgb, depth, K, 0.5) is not None
    assert fp.process(rgb, depth, K, 0.4) is None and fp.last_drop.reason is DropReason.OUT_OF_ORDER
    assert fp.process(rgb, depth, K, 0.5) is None and fp.last_drop.reason is DropReason.OUT_OF_ORDER
    assert fp.process(rgb, depth, K, 0.6) is not None


def _confirmed_track(fp, t0_s):
    frame = None
    for k in range(6):
        t = t0_s + k / 15.0
        odom(fp, t)
        frame = fp.process(*person_frame(4.0 - 0.05 * k), K, t)
    (track,) = frame.tracks
    assert track.state is TrackState.CONFIRMED
    return track


@pytest.mark.parametrize("jump", ["teleport", "backwards"])
def test_odometry_teleport_or_clock_backwards_resets_the_tracker(jump):
    fp = processor()
    first = _confirmed_track(fp, 50.0)
    if jump == "teleport":
        status = odom(fp, 50.4, x=25.0)
        t_next = 50.4
    else:
        status = odom(fp, 10.0)
        t_next = 10.0
    assert status is (OdomStatus.JUMP if jump == "teleport" else OdomStatus.BACKWARDS) and status.reset_needed
    assert fp.resets == 1
    frame = fp.process(*person_frame(4.0), K, t_next)   # earlier stamp is fine after a reset
    assert frame is not None, fp.last_drop
    (track,) = frame.tracks
    assert track.id != first.id and track.state is TrackState.TENTATIVE and track.hits == 1


def test_a_failing_detector_drops_the_frame_and_says_why():
    fp = processor(BrokenDetector())
    odom(fp, 0.0)
    odom(fp, 1.0)
    assert fp.process(*person_frame(3.0), K, 0.5) is None
    assert fp.last_drop.reason is DropReason.DETECTOR_FAILED and "model exploded" in fp.last_drop.detail


def test_no_person_gives_an_empty_frame_not_a_drop():
    fp = processor()
    odom(fp, 0.0)
    odom(fp, 1.0)
    frame = fp.process(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16), K, 0.5)
    assert frame is not None and frame.tokens == () and frame.tracks == ()


def test_person_without_valid_depth_keeps_its_token_but_is_not_tracked():
    fp = processor()
    odom(fp, 0.0)
    odom(fp, 1.0)
    rgb, _ = person_frame(3.0)
    frame = fp.process(rgb, np.zeros((H, W), np.uint16), K, 0.5)
    assert len(frame.tokens) == 1 and frame.tokens[0].position is None and frame.tracks == ()


def test_bgr_lexical_params_are_refused():
    from perception.lexical import LexicalParams

    fp = processor()
    with pytest.raises(ValueError, match="RGB"):
        FrameProcessor(fp.detector, fp.egomotion, fp.pipeline, LexicalParams(bgr=True))


@pytest.mark.model
def test_real_detector_finds_the_astronaut_and_places_it():
    """YOLOX-Nano on the astronaut photo pasted into a 640x480 frame with depth 2.0 m under it."""
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it from ../shared/models)")
    from skimage import data, transform

    from deepspatial.model_store import open_detector

    cfg = config.Config()
    fp = perception_factory.build_frame_processor(cfg, open_detector(cfg.detector))
    photo = (transform.resize(data.astronaut(), (360, 360), anti_aliasing=True) * 255).astype(np.uint8)
    rgb = np.full((H, W, 3), 120, np.uint8)
    rgb[60:420, 140:500] = photo
    depth = np.zeros((H, W), np.uint16)
    depth[60:420, 140:500] = 2000
    odom(fp, 0.0)
    odom(fp, 1.0)
    frame = fp.process(rgb, depth, K, 0.5)
    people = [t for t in frame.tokens if t.class_name == "person"]
    assert people and people[0].score >= 0.8
    assert people[0].position[0] == pytest.approx(2.0, abs=0.02)   # 2 m ahead of the base in odom
    assert frame.timings_ms["detector"] > 0.0

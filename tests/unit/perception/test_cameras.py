"""Several cameras into one tracker: the visibility rule (a camera misses only what it could see), the
reorder rule for interleaved frames, and every frame's CameraView."""
import math

import numpy as np
import pytest

from perception.frame_processor import DropReason, view_contains
from perception.tracking import KalmanTracker
from perception.tracking_paper import PaperTracker
from perception.types import Box, CameraView, Token, TrackState
from supervisor import config, perception_factory
from tests.unit.perception.test_frame_processor import K, RedBlobDetector, odom, person_frame

FRONT = CameraView("front", 0.0, 0.0, 0.0, 0.0, 0.6, 6.0)   # at the origin, facing +x


def token(x, y, t):
    return Token("person", 0.9, Box(320, 240, 50, 100), t, None, (x, y, 0.8), 128, 100.0, 50)


def front_sees(x, y):
    return view_contains(FRONT, x, y)


def test_view_contains_is_the_sector_in_range_and_inside_the_field_of_view():
    assert front_sees(3.0, 0.0) and front_sees(3.0, 1.5)
    assert not front_sees(-3.0, 0.0) and not front_sees(3.0, 3.0) and not front_sees(6.5, 0.0)


@pytest.mark.parametrize("tracker_kind", ["kalman", "paper"])
def test_a_track_behind_the_front_camera_survives_many_front_only_updates(tracker_kind):
    """Confirmed by the rear camera at x = -3, then ten front-only updates (30 Hz, none sees it): still there,
    not missed; without the rule the same updates count it missed (Kalman: lost)."""
    def run(visible):
        tracker = KalmanTracker() if tracker_kind == "kalman" else PaperTracker()
        t = 10.0
        for k in range(5):                       # the rear camera: a person standing 3 m behind
            t = 10.0 + k / 30.0
            tracks = tracker.update([token(-3.0, 0.0, t)], t)
        for k in range(1, 11):                   # the front camera: nothing ahead
            tracks = tracker.update([], t + k / 30.0, **({"visible": visible} if visible else {}))
        return tracks

    tracks = run(front_sees)
    assert len(tracks) == 1 and tracks[0].position[0] == pytest.approx(-3.0, abs=0.05)
    if tracker_kind == "kalman":
        assert tracks[0].state is TrackState.CONFIRMED and tracks[0].misses == 0
        (lost,) = run(None)
        assert lost.state is TrackState.LOST and lost.misses == 10
    else:
        assert run(None) == []                   # the papers' frame-to-frame rule forgets it at once


def test_a_track_the_camera_could_see_is_still_missed():
    tracker = KalmanTracker()
    for k in range(5):
        tracker.update([token(3.0, 0.0, k / 30.0)], k / 30.0)
    (track,) = tracker.update([], 5 / 30.0, visible=front_sees)
    assert track.misses == 1 and track.state is TrackState.LOST


TWO = {"cameras": {"front": {"translation_m": [0.0, 0.0, 0.5]},
                   "rear": {"translation_m": [-0.3, 0.0, 0.5], "rpy_rad": [0.0, 0.0, math.pi],
                            "color_topic": "rear/color", "depth_topic": "rear/depth", "camera_info_topic": "rear/info"}}}


def two_cameras():
    return perception_factory.build_frame_processor(config.validate(TWO), RedBlobDetector())


def empty_frame():
    return np.full((480, 640, 3), 90, np.uint8), np.zeros((480, 640), np.uint16)


def test_a_person_behind_seen_by_the_rear_camera_stays_one_confirmed_track_through_front_frames():
    fp = two_cameras()
    for k in range(40):
        odom(fp, 10.0 + k / 60.0)
    rear_rgb, rear_depth = person_frame(2.7)     # 2.7 m behind the rear camera: x = -3.0 in odom
    frames = []
    for k in range(15):
        t = 10.0 + k / 30.0
        name, (rgb, depth) = ("rear", (rear_rgb, rear_depth)) if k % 2 == 0 else ("front", empty_frame())
        frame = fp.process(rgb, depth, K, t, camera=name)
        assert frame is not None, fp.last_drop
        assert frame.view.camera == name
        frames.append(frame)
    rear_view = frames[0].view
    assert rear_view.x == pytest.approx(-0.3) and abs(rear_view.yaw) == pytest.approx(math.pi)
    assert rear_view.half_fov_rad == pytest.approx(math.atan(640 / (2 * 600.0))) and rear_view.range_m == 6.0
    last = frames[-1]                            # a rear frame; the front frames between missed nothing
    (track,) = last.tracks
    assert track.state is TrackState.CONFIRMED and track.position[0] == pytest.approx(-3.0, abs=0.1)
    assert all(t.misses == 0 for f in frames[1:] for t in f.tracks)


def test_interleaved_frames_a_little_out_of_order_are_applied_at_the_last_stamp_older_ones_dropped():
    fp = two_cameras()
    for k in range(40):
        odom(fp, 10.0 + k / 30.0)
    rgb, depth = empty_frame()
    assert fp.process(rgb, depth, K, 11.0, camera="front").stamp_s == 11.0
    assert fp.process(rgb, depth, K, 10.9, camera="rear") is None    # 100 ms older than the tracker: dropped
    assert fp.last_drop.reason is DropReason.OUT_OF_ORDER and "more than 0.05 s" in fp.last_drop.detail
    late = fp.process(rgb, depth, K, 10.97, camera="rear")          # 30 ms older: applied at the last stamp
    assert late.stamp_s == pytest.approx(11.0 + 1e-6, abs=1e-9)                # just after, so still newer
    assert late.view.stamp_s == 10.97 and late.view.camera == "rear"
    assert fp.process(rgb, depth, K, 10.96, camera="rear") is None   # not after its own camera's last
    assert fp.last_drop.reason is DropReason.OUT_OF_ORDER and "previous frame at 10.970" in fp.last_drop.detail
    assert fp.process(rgb, depth, K, 11.0, camera="front") is None   # one camera: not after the previous
    assert fp.process(rgb, depth, K, 11.1, camera="front").stamp_s == 11.1
    same = fp.process(rgb, depth, K, 11.1, camera="rear")            # synchronised cameras: the same stamp
    assert same.stamp_s == pytest.approx(11.1 + 1e-6, abs=1e-9) and same.view.stamp_s == 11.1
    with pytest.raises(ValueError, match="unknown camera"):
        fp.process(rgb, depth, K, 11.1, camera="left")


def test_one_camera_frames_carry_the_front_view():
    fp = perception_factory.build_frame_processor(config.Config(), RedBlobDetector())
    odom(fp, 1.0, x=1.0, yaw=0.5)
    odom(fp, 1.1, x=1.0, yaw=0.5)
    rgb, depth = person_frame(3.0)
    view = fp.process(rgb, depth, K, 1.05).view
    assert view == CameraView("front", 1.05, 1.0, 0.0, 0.5, math.atan(640 / 1200.0), 6.0)

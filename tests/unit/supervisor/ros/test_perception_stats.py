"""PerceptionStats (what /diagnostics says) and LatestSlot (newest-wins hand-over), without ROS."""
import threading

import pytest

from perception.frame_processor import Drop, DropReason
from perception.types import Frame, Track, TrackState
from supervisor.ros.latest import LatestSlot
from supervisor.ros.perception_stats import ERROR, OK, WARN, PerceptionStats


def _frame(detector_ms=8.0, total_ms=12.0, states=(TrackState.CONFIRMED, TrackState.TENTATIVE)):
    tracks = tuple(Track(i, "person", True, True, s, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0,) * 4, 3, 0, 1.0, 0.0)
                   for i, s in enumerate(states))
    return Frame(0.0, (), tracks, (), None, {"detector": detector_ms, "total": total_ms})


def test_drops_are_counted_by_reason_and_logged_once_per_kind_per_period():
    st = PerceptionStats(odom_timeout_s=0.5, log_period_s=5.0)
    mono = Drop(DropReason.BAD_COLOUR, "unsupported colour encoding 'mono8' (rgb8, bgr8)", 1.0)
    trunc = Drop(DropReason.BAD_COLOUR, "image data truncated: 100 bytes, expected 921600", 1.1)
    trunc2 = Drop(DropReason.BAD_COLOUR, "image data truncated: 200 bytes, expected 921600", 1.2)
    assert "mono8" in st.dropped(0.0, mono)
    assert st.dropped(1.0, mono) is None and st.dropped(2.0, mono) is None
    assert "truncated" in st.dropped(2.5, trunc)               # a different problem, same reason: logged
    assert st.dropped(3.0, trunc2) is None                     # same problem, other numbers: suppressed
    line = st.dropped(5.5, mono)
    assert line and "2 similar not logged" in line and "(6 so far for bad_colour_image)" in line
    assert st.drops == {"bad_colour_image": 6}
    assert st.dropped(6.0, Drop(DropReason.SUPERSEDED, "newer frame", 2.0), count=3).startswith("dropped 3 frames")
    assert st.drops["superseded"] == 3


def test_report_levels_follow_odometry_drops_and_progress():
    st = PerceptionStats(odom_timeout_s=0.5, rate_window_s=2.0)
    r = st.report(0.0)
    assert r.level == ERROR and r.message == "no odometry received" and r.value("odometry_age_s") == "none received"
    st.odom_received(1.0)
    for k in range(10):
        st.pair_received(1.0 + 0.1 * k)
        st.frame_processed(1.0 + 0.1 * k, _frame(detector_ms=5.0 + k), latency_ms=20.0)
    r = st.report(1.2)
    assert r.level == OK and r.value("frame_rate_hz") == "5.00" and r.value("confirmed_tracks") == "1"
    assert r.value("detector_ms_median") == "9.50" and r.value("frames_processed") == "10"
    assert float(r.value("odometry_age_s")) == pytest.approx(0.2)
    st.dropped(1.3, Drop(DropReason.SIZE_MISMATCH, "colour is 640x480 but depth is 320x240", 1.3))
    r = st.report(1.4)
    assert r.level == WARN and "size_mismatch: colour is 640x480 but depth is 320x240" in r.message
    assert r.value("dropped.size_mismatch") == "1" and r.value("frames_dropped") == "1"
    assert r.value("last.size_mismatch") == "colour is 640x480 but depth is 320x240"
    assert st.report(1.45).level == OK                           # "since the last report" was reset
    assert st.report(2.0).level == ERROR and "odometry silent for 1.00 s" in st.report(2.0).message


def test_no_pair_in_the_window_is_a_warning_unless_no_frames_are_expected():
    st = PerceptionStats(odom_timeout_s=0.5, rate_window_s=1.0)
    st.odom_received(10.0)
    r = st.report(10.1)
    assert r.level == WARN and r.message == "no colour/depth pair received in the last 1 s", r.message
    assert st.report(10.1, expecting_frames=False).level == OK      # a managed node, inactive
    st.pair_received(10.05)
    st.frame_processed(10.05, _frame(detector_ms=5.0), latency_ms=20.0)
    assert st.report(10.1).level == OK


def test_frames_arriving_but_none_processed_is_an_error_naming_the_last_drop():
    st = PerceptionStats(odom_timeout_s=0.5, rate_window_s=1.0)
    for k in range(5):
        st.odom_received(10.0 + 0.1 * k)
        st.pair_received(10.0 + 0.1 * k)
        st.dropped(10.0 + 0.1 * k, Drop(DropReason.NO_CAMERA_INFO, "no CameraInfo received on /info", 10.0))
    r = st.report(10.45)
    assert r.level == ERROR and "none processed" in r.message and "no_camera_info" in r.message


def test_latest_slot_hands_over_the_newest_and_returns_the_superseded():
    slot = LatestSlot()
    assert slot.put(1) is None
    assert slot.put(2) == 1
    assert slot.take(0.0) == 2 and slot.take(0.01) is None
    got = []
    t = threading.Thread(target=lambda: got.append(slot.take(5.0)))
    t.start()
    slot.put(3)
    t.join(5.0)
    assert got == [3]
    t = threading.Thread(target=lambda: got.append(slot.take(5.0)))
    t.start()
    slot.close()
    t.join(5.0)
    assert not t.is_alive() and got == [3, None] and slot.closed


def test_every_timed_stage_is_reported_with_median_and_p99():
    stats = PerceptionStats(odom_timeout_s=0.5)
    for k in range(100):
        stats.frame_processed(float(k), _frame(detector_ms=float(k)), 20.0, {"convert": 1.0, "publish_tracks": 0.5})
    report = stats.report(100.0)
    assert report.value("stage.detector_ms_median") == "49.50" and report.value("stage.detector_ms_p99") == "98.01"
    assert report.value("stage.convert_ms_median") == "1.00" and report.value("stage.publish_tracks_ms_p99") == "0.50"
    assert report.value("stage.total_ms_median") == "12.00"


def test_coasted_frames_are_counted_and_kept_out_of_the_frame_to_tracks_figures():
    stats = PerceptionStats(odom_timeout_s=0.5)
    for k in range(10):
        stats.frame_processed(float(k), _frame(total_ms=20.0))
        stats.frame_processed(k + 0.5, Frame(k + 0.5, (), (), (), None, {"coast": 1.0, "prediction": 1.0},
                                             detected=False))
    report = stats.report(10.0)
    assert report.value("frames_processed") == "20" and report.value("frames_coasted") == "10"
    assert report.value("frame_to_tracks_ms_median") == "20.00" and report.value("stage.coast_ms_median") == "1.00"


def test_oldest_of_latest_keeps_each_cameras_newest_and_hands_over_the_oldest_stamp_first():
    from supervisor.ros.latest import OldestOfLatest

    slots = OldestOfLatest()
    assert slots.put("front", 2.0, "f2") is None
    assert slots.put("rear", 1.9, "r1.9") is None
    assert slots.put("front", 2.1, "f2.1") == "f2"          # superseded: the caller counts it
    assert slots.take(0.0) == "r1.9" and slots.take(0.0) == "f2.1" and slots.take(0.01) is None
    slots.put("rear", 3.0, "r3")
    slots.clear()
    assert slots.take(0.01) is None
    slots.close()
    assert slots.take(5.0) is None


def test_oldest_of_latest_hands_over_a_named_cameras_item_or_none_and_leaves_the_others():
    """The worker's turn: ``take(key=...)`` returns that camera's pending item even when another's is older,
    and None (after the timeout) when it has none, taking nothing else."""
    import threading

    from supervisor.ros.latest import OldestOfLatest

    slots = OldestOfLatest()
    slots.put("rear", 1.0, "r1")
    slots.put("front", 2.0, "f2")
    assert slots.take(0.0, key="front") == "f2"
    assert slots.take(0.01, key="front") is None
    threading.Timer(0.05, lambda: slots.put("front", 3.0, "f3")).start()
    assert slots.take(5.0, key="front") == "f3"    # waits for that camera, not for any
    assert slots.take(0.0) == "r1"


def test_with_several_cameras_the_report_counts_each_cameras_frames():
    from perception.frame_processor import Drop, DropReason
    from supervisor.ros.perception_stats import PerceptionStats

    st = PerceptionStats(odom_timeout_s=0.5, cameras=("front", "rear"))
    st.pair_received(1.0, "front")
    st.pair_received(1.0, "rear")
    st.dropped(1.0, Drop(DropReason.SUPERSEDED, "newer", 1.0), camera="rear")
    r = st.report(1.1)
    assert (r.value("camera.front.frames_received"), r.value("camera.rear.frames_received"),
            r.value("camera.rear.frames_dropped"), r.value("camera.front.frames_dropped")) == ("1", "1", "1", "0")
    assert PerceptionStats(odom_timeout_s=0.5, cameras=("front",)).report(0.0).value(
        "camera.front.frames_received") is None                   # one camera: the keys as before


@pytest.mark.parametrize("n", [1, 2, 3, 10, 299, 300])
def test_the_reported_median_and_p99_are_numpys_on_the_same_samples(n):
    import numpy as np

    from supervisor.ros.perception_stats import _quantiles

    samples = np.random.default_rng(n).gamma(2.0, 5.0, n).tolist()
    median, p99 = _quantiles(samples)
    assert median == pytest.approx(np.median(samples), abs=1e-12)
    assert p99 == pytest.approx(np.percentile(samples, 99), abs=1e-12)

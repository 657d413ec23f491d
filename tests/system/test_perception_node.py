"""The perception node over a real DDS graph: three processes (camera publisher, node, this test listening).

The publisher (testbed.ros_camera_publisher) renders the astronaut billboard walking at the camera at a known
ground speed while the robot drives forward, and sends RGB-D + CameraInfo + odometry at 15 Hz from one
clock; the node runs the real YOLOX-Nano model. The tracks topic must show the person as one confirmed
dynamic track at the right speed with its 1/3/5 s predictions; malformed frames must be dropped with a
diagnostic naming the reason, without stopping the node or the good frames after them.
"""
import json
import math
import os
import signal
import threading

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from perception import codec  # noqa: E402
from perception.types import TrackState  # noqa: E402
from supervisor.ros import ros_io  # noqa: E402
from testbed.ros_harness import BackgroundNode, RosProcess, new_domain_id, ros_env, wait_until  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(90)]

MODEL = os.environ.get("DEEPSPATIAL_MODEL")
PERSON_SPEED_MPS, ROBOT_SPEED_MPS, RATE_HZ = 1.0, 0.2, 15.0


@pytest.fixture
def model():
    if not MODEL:
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it from ../shared/models/yolox_nano)")
    if not os.path.isfile(MODEL):
        pytest.skip(f"DEEPSPATIAL_MODEL={MODEL} is not a file")
    return MODEL


class Listener:
    """This process's side of the graph: collects tracks messages and the node's diagnostics."""

    def __init__(self, domain_id: int):
        self._bg = BackgroundNode("perception_test_listener", domain_id)
        self.node = self._bg.node
        self.tracks: list[dict] = []
        self.diagnostics: list[dict] = []
        self._lock = threading.Lock()
        self.subs = [self.node.create_subscription(String, "/deepspatial/tracks", self._on_tracks, ros_io.DATA_QOS),
                     self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, ros_io.DATA_QOS)]

    def _on_tracks(self, msg):
        with self._lock:
            self.tracks.append(json.loads(msg.data))

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == "/deepspatial_perception":
                d = {kv.key: kv.value for kv in st.values}
                d["_level"], d["_message"] = st.level[0], st.message
                with self._lock:
                    self.diagnostics.append(d)

    def matched(self) -> bool:
        return all(sub.get_publisher_count() > 0 for sub in self.subs)

    def tracks_at(self, stamp_s: float):
        with self._lock:
            return next((m for m in self.tracks if abs(m["stamp_s"] - stamp_s) < 1e-4), None)

    def close(self):
        self._bg.close()


@pytest.fixture
def graph(tmp_path):
    """A fresh domain, this process listening, and a way to start the node and the publisher in it."""
    domain = new_domain_id()
    env = ros_env(domain, ROS_LOG_DIR=str(tmp_path / "ros_log"))
    cfg = tmp_path / "perception.yaml"
    cfg.write_text("ros:\n  diagnostics_period_s: 0.25\ncamera:\n  translation_m: [0.0, 0.0, 0.5]\n")
    listener = Listener(domain)
    procs = []

    def start(*publisher_args, rate_hz=RATE_HZ, config_extra="", config=None):
        cfg.write_text(config if config is not None else cfg.read_text() + config_extra)
        node = RosProcess(["-m", "deepspatial.perception_main", "--config", str(cfg)], env, name="perception node")
        procs.append(node)
        # the publisher starts once this process hears the node, so no diagnostics are missed
        try:
            wait_until(listener.matched, 90.0, what="the node's tracks and diagnostics publishers")
        except TimeoutError:
            raise AssertionError("the node never published; its output:\n" + node.output()) from None
        pub = RosProcess(["-m", "testbed.ros_camera_publisher", "--rate", str(rate_hz), "--camera-height", "0.5",
                          *publisher_args], env, name="camera publisher")
        procs.insert(0, pub)
        return node, pub

    yield listener, start
    for p in procs:
        p.stop()
    listener.close()


def _event(proc: RosProcess, name: str, timeout_s: float) -> dict:
    line = proc.wait_for_line(lambda s: s.startswith("{") and f'"event": "{name}"' in s, timeout_s)
    return json.loads(line)


def _last_frame(listener: Listener, start: dict, done: dict, node: RosProcess) -> dict:
    """The tracks message of the very last frame (never superseded: nothing newer comes after it)."""
    last_stamp = start["t0"] + (done["frames"] - 1) / start["rate_hz"]
    try:
        return wait_until(lambda: listener.tracks_at(last_stamp), 15.0, what="the last frame's tracks")
    except TimeoutError:
        raise AssertionError("no tracks for the last frame; node output:\n" + node.output()) from None


@pytest.mark.model
def test_walking_person_is_one_confirmed_track_at_its_true_speed_with_predictions(model, graph):
    listener, start_graph = graph
    node, pub = start_graph("--person-speed", str(PERSON_SPEED_MPS),
                            "--robot-speed", str(ROBOT_SPEED_MPS), "--start-range", "6.0", "--end-range", "3.2")
    start = _event(pub, "start", 45)
    done = _event(pub, "done", 20)
    msg = _last_frame(listener, start, done, node)
    frame = codec.decode_frame(msg)
    confirmed = [t for t in frame.tracks if t.state is TrackState.CONFIRMED]
    assert len(confirmed) == 1, f"expected one confirmed track, got {frame.tracks}"
    (track,) = confirmed
    assert track.class_name == "person" and track.dynamic and track.alive
    assert abs(track.speed_mps - PERSON_SPEED_MPS) <= 0.15, track
    assert math.cos(track.heading_rad) < -0.95                     # walking along -x, at the robot
    t_rel = frame.stamp_s - start["t0"]
    person_x = start["start_range_m"] - PERSON_SPEED_MPS * t_rel   # odom frame: robot started at the origin
    assert track.position[0] == pytest.approx(person_x, abs=0.25) and abs(track.position[1]) < 0.25
    assert frame.robot.x == pytest.approx(ROBOT_SPEED_MPS * t_rel, abs=0.02)
    assert frame.robot.v_mps == pytest.approx(ROBOT_SPEED_MPS)
    (fc,) = [f for f in frame.forecasts if f.track_id == track.id]
    preds = {p.horizon_s: p for p in fc.predictions}
    assert sorted(preds) == [1.0, 3.0, 5.0]
    xs = [preds[h].position[0] for h in (1.0, 3.0, 5.0)]
    assert xs[0] < track.position[0] and xs[0] > xs[1] > xs[2]     # further along -x the further ahead
    assert xs[0] == pytest.approx(track.position[0] - track.speed_mps, abs=0.3)
    assert preds[1.0].sigma_m < preds[3.0].sigma_m < preds[5.0].sigma_m
    assert set(msg["timings_ms"]) == {"letterbox", "inference", "postprocess", "detector", "lexical", "tracking",
                                      "prediction", "total"}
    # the node reports itself (every stage timed, its own conversion and publishing too), and stops on SIGTERM
    wait_until(lambda: any(int(d["frames_processed"]) >= 10 for d in listener.diagnostics), 5.0,
               what="diagnostics counting the processed frames")
    diag = next(d for d in reversed(listener.diagnostics) if int(d["frames_processed"]) >= 10)
    for stage in ("convert", "letterbox", "inference", "postprocess", "lexical", "tracking", "prediction",
                  "publish_tracks", "publish_tokens_markers"):
        assert float(diag[f"stage.{stage}_ms_median"]) >= 0.0 and f"stage.{stage}_ms_p99" in diag, stage
    assert float(diag["stage.inference_ms_median"]) > 0.0
    assert node.stop(signal.SIGTERM) == 0, node.output()
    assert any("perception node stopped" in line for line in node.lines), node.output()


#: The detector's cap in the coasting test: well below the frames a loaded machine still gets through at 30 Hz
#: (12 a second beside two CPU hogs and another test file), so frames between detections occur on any machine.
DETECTOR_CAP_HZ = 7.5


@pytest.mark.model
def test_a_30hz_camera_with_the_detector_capped_coasts_the_frames_between_detections_on_the_person(model, graph):
    """Coasted frames carry the person on at its speed between detections; they are counted apart."""
    listener, start_graph = graph
    node, pub = start_graph("--person-speed", str(PERSON_SPEED_MPS), "--start-range", "6.0", "--end-range", "3.5",
                            rate_hz=30.0, config_extra=f"detector:\n  max_rate_hz: {DETECTOR_CAP_HZ}\n")
    start = _event(pub, "start", 45)
    done = _event(pub, "done", 20)
    _last_frame(listener, start, done, node)
    with listener._lock:
        frames = [codec.decode_frame(m) for m in listener.tracks if m["stamp_s"] >= start["t0"]]
    coasted = [f for f in frames if not f.detected]
    detected = [f for f in frames if f.detected]
    # how many frames coast depends on how busy the machine is (a slow node lets frames be superseded); what
    # must hold on any machine: both kinds occur, and on average detections do not beat the cap
    # (one may follow a late one by half a period: DetectionRate keeps the average, not each gap)
    assert len(coasted) >= 5 and len(detected) >= 5, (len(coasted), len(detected), len(frames))
    span_s = detected[-1].stamp_s - detected[0].stamp_s
    assert (len(detected) - 1) / span_s <= DETECTOR_CAP_HZ * 1.05, (len(detected), span_s)
    assert all(set(f.timings_ms) == {"coast", "prediction"} and f.tokens == () for f in coasted)
    late = [f for f in coasted if f.stamp_s - start["t0"] > 1.5]    # the track confirmed and at speed
    assert late
    for f in late:
        (track,) = [t for t in f.tracks if t.state is TrackState.CONFIRMED]
        person_x = start["start_range_m"] - PERSON_SPEED_MPS * (f.stamp_s - start["t0"])
        assert track.position[0] == pytest.approx(person_x, abs=0.25), (f.stamp_s, track)
        assert track.last_stamp_s < f.stamp_s                     # measured on an earlier frame
    wait_until(lambda: any(int(d.get("frames_coasted", 0)) >= len(coasted) for d in listener.diagnostics), 5.0,
               what="diagnostics counting the coasted frames")


@pytest.mark.model
def test_malformed_frames_are_dropped_with_reasons_and_good_frames_still_processed(model, graph):
    listener, start_graph = graph
    node, pub = start_graph("--scenario", "malformed", "--phase-frames", "5", "--frames", "20",
                            "--person-speed", "1.0", "--start-range", "5.5", "--end-range", "3.5")
    start = _event(pub, "start", 45)
    done = _event(pub, "done", 20)
    events = [json.loads(s) for s in list(pub.lines) if s.startswith("{")]
    phases = {e["name"]: e["first_stamp"] for e in events if e["event"] == "phase"}
    assert list(phases) == ["no_camera_info", "yuv422_colour", "size_mismatch", "truncated_colour", "8uc1_depth",
                            "stale_stamp", "good"]
    msg = _last_frame(listener, start, done, node)
    assert node.proc.poll() is None, node.output()                 # survived every bad frame
    # only good frames made tracks, and they made a confirmed person. The no_camera_info phase sends good images:
    # under load its last pair can be paired after the next phase's CameraInfo arrived (rclpy's executor takes
    # ready topics in its own order), and is then rightly processed; its drops are checked in the diagnostics.
    early = [(m["stamp_s"] - start["t0"], [t.get("class_name") for t in m.get("tracks", [])]) for m in listener.tracks
             if phases["yuv422_colour"] - 1e-6 <= m["stamp_s"] < phases["good"] - 1e-6]
    assert not early, (early, {k: v - start["t0"] for k, v in phases.items()}, node.output())
    frame = codec.decode_frame(msg)
    assert any(t.class_name == "person" and t.state is TrackState.CONFIRMED for t in frame.tracks), frame.tracks

    expected = {"no_camera_info": "no CameraInfo received", "bad_colour_image": "image data truncated",
                "size_mismatch": "colour is 640x480 but depth is 320x240",
                "bad_depth_image": "unsupported depth encoding '8UC1'",
                "before_odometry": "older than the odometry history"}

    def final_report():
        for d in reversed(listener.diagnostics):
            if int(d["frames_processed"]) >= 5 and all(f"dropped.{k}" in d for k in expected):
                return d
        return None

    report = wait_until(final_report, 5.0, what="diagnostics counting every drop reason")
    for reason, text in expected.items():
        assert int(report[f"dropped.{reason}"]) >= 1, report
        assert text in report[f"last.{reason}"], (reason, report)
    assert int(report["dropped.bad_colour_image"]) >= 2               # yuv422 and truncated
    # while only bad frames came, the status was not OK and its message named the reason
    assert any(d["_level"] >= 1 and any(r in d["_message"] for r in expected) for d in listener.diagnostics), \
        [(d["_level"], d["_message"]) for d in listener.diagnostics]
    # each kind of problem is logged, once: five bad frames of a kind within the 5 s log period
    logged = "\n".join(node.lines)
    for text in ("unsupported colour encoding 'yuv422'", *expected.values()):
        assert logged.count(text) == 1, (text, node.output())


TWO_CAMERAS = """cameras:
  front:
    translation_m: [0.0, 0.0, 0.5]
    color_topic: /camera/camera/color/image_raw
    depth_topic: /camera/camera/aligned_depth_to_color/image_raw
    camera_info_topic: /camera/camera/color/camera_info
  side:
    translation_m: [0.0, 0.05, 0.5]
    color_topic: /side/color/image_raw
    depth_topic: /side/aligned_depth_to_color/image_raw
    camera_info_topic: /side/color/camera_info
"""


@pytest.mark.model
def test_two_cameras_seeing_one_person_give_one_confirmed_track_and_each_frame_names_its_camera(model, graph):
    """Two cameras 5 cm apart, both facing the walking person: their tokens join one tracker, so the person is
    one confirmed track, and every tracks message carries the view of the camera it came from."""
    listener, start_graph = graph
    node, pub = start_graph("--person-speed", str(PERSON_SPEED_MPS), "--start-range", "6.0", "--end-range", "3.2",
                            "--extra-camera", "/side",
                            config="ros:\n  diagnostics_period_s: 0.25\n" + TWO_CAMERAS)
    start = _event(pub, "start", 45)
    done = _event(pub, "done", 20)
    _last_frame(listener, start, done, node)
    with listener._lock:
        frames = [codec.decode_frame(m) for m in listener.tracks if m["stamp_s"] >= start["t0"]]
    assert all(f.view is not None for f in frames)
    by_camera = {name: [f for f in frames if f.view.camera == name] for name in ("front", "side")}
    assert all(len(v) >= 5 for v in by_camera.values()), {k: len(v) for k, v in by_camera.items()}
    for name, y in (("front", 0.0), ("side", 0.05)):
        view = by_camera[name][-1].view
        assert view.y == pytest.approx(y, abs=1e-6) and view.yaw == pytest.approx(0.0, abs=1e-6)
        assert view.range_m == pytest.approx(6.0) and 0.3 < view.half_fov_rad < 1.2, view
    late = [f for f in frames if f.stamp_s - start["t0"] > 1.0]
    assert late
    for f in late:   # one person, seen by both: one confirmed track, in every frame of either camera
        confirmed = [t for t in f.tracks if t.state is TrackState.CONFIRMED]
        assert len(confirmed) == 1, (f.view.camera, f.stamp_s - start["t0"], f.tracks)
    assert len({t.id for f in late for t in f.tracks if t.state is TrackState.CONFIRMED}) == 1
    report = wait_until(lambda: next((d for d in reversed(listener.diagnostics)
                                      if int(d.get("camera.side.frames_processed", 0)) >= 5), None), 5.0,
                        what="per-camera diagnostics")
    assert int(report["camera.front.frames_received"]) >= int(report["camera.front.frames_processed"]) >= 5


class BlockingDetector:
    """Holds every detect() until released, so the test can feed odometry while a frame is in hand."""

    def __init__(self):
        self.entered = threading.Event()
        self.release = threading.Event()
        self.calls = 0

    def detect(self, image):
        from perception.types import Box, Detection

        self.calls += 1
        self.entered.set()
        assert self.release.wait(20.0)
        h, w = image.shape[:2]
        return [Detection(Box(w / 2, h / 2, w / 4, h / 2), "person", 0.9)]


def test_odometry_keeps_flowing_while_a_frame_is_processed_and_newest_frame_wins():
    """In one process, no model: the node's worker holds a frame in the detector; odometry still lands,
    two more frames arrive and wait in their readers (the newer replaces the older there, no copy), and after
    release the newest is processed and tokens, tracks and markers flow."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, Image
    from visualization_msgs.msg import Marker, MarkerArray

    import numpy as np

    from supervisor import config, perception_factory
    from supervisor.ros.perception_node import PerceptionNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id(), signal_handler_options=SignalHandlerOptions.NO)
    cfg = config.merge(config.Config(), {"ros": {"diagnostics_period_s": 0.1}})
    detector = BlockingDetector()
    node = PerceptionNode(cfg, perception_factory.build_frame_processor(cfg, detector), context=ctx)
    io = rclpy.create_node("fake_camera", context=ctx)
    got = {"tokens": [], "tracks": [], "markers": []}
    io.create_subscription(String, "/deepspatial/tokens", lambda m: got["tokens"].append(json.loads(m.data)),
                           ros_io.DATA_QOS)
    io.create_subscription(String, "/deepspatial/tracks", lambda m: got["tracks"].append(json.loads(m.data)),
                           ros_io.DATA_QOS)
    io.create_subscription(MarkerArray, "/deepspatial/markers", lambda m: got["markers"].append(m), ros_io.DATA_QOS)
    pubs = {k: io.create_publisher(t, topic, ros_io.SENSOR_QOS) for k, t, topic in (
        ("color", Image, cfg.ros.color_topic), ("depth", Image, cfg.ros.depth_topic),
        ("info", CameraInfo, cfg.ros.camera_info_topic), ("odom", Odometry, cfg.ros.odom_topic))}
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(io)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        wait_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 10.0, what="node subscriptions")
        wait_until(lambda: io.count_publishers("/deepspatial/markers") > 0, 10.0, what="node publishers")
        rgb = np.full((48, 64, 3), 100, np.uint8)
        depth = np.full((48, 64), 3000, np.uint16)

        def odom(t):
            m = Odometry()
            ros_io.s_to_stamp(t, m.header.stamp)
            m.pose.pose.orientation.w = 1.0
            pubs["odom"].publish(m)

        def frame(t):
            # the camera info first, and known to the node before the images: a frame carries the intrinsics
            # known when it arrived, and callbacks of different topics come in no promised order
            info = CameraInfo(width=64, height=48, k=[50.0, 0, 32, 0, 50.0, 24, 0, 0, 1])

            def known():
                pubs["info"].publish(info)
                return node.cameras["front"].intrinsics is not None
            wait_until(known, 10.0, interval_s=0.05, what="the node to hold the camera info")
            for key, arr, enc in (("color", rgb, "rgb8"), ("depth", depth, "16UC1")):
                m = Image()
                ros_io.numpy_to_image(arr, enc, m)
                ros_io.s_to_stamp(t, m.header.stamp)
                pubs[key].publish(m)

        odom(0.0)
        odom(0.1)
        wait_until(lambda: node.processor.egomotion.span_s == (0.0, 0.1), 10.0, what="first odometry")
        frame(0.05)
        assert detector.entered.wait(10.0), "the frame never reached the detector"
        for k in range(2, 11):                     # the worker is blocked in detect(); odometry must still land
            odom(0.1 * k)
        wait_until(lambda: node.processor.egomotion.span_s[1] == pytest.approx(1.0), 10.0,
                   what="odometry received while the detector is busy")
        frame(0.5)
        frame(0.9)
        odom(1.1)   # received after both frames were in the readers: the images wait there, not taken
        wait_until(lambda: node.processor.egomotion.span_s[1] == pytest.approx(1.1), 10.0,
                   what="odometry received after the two frames")
        assert node.stats.pairs_received == 1 and node.input._thread.is_alive()
        detector.release.set()
        wait_until(lambda: len(got["tracks"]) >= 2 and got["markers"] and got["tokens"], 10.0,
                   what="tokens, tracks and markers of the two processed frames")
        # the 0.5 s frame was replaced in its reader: never copied out, never paired, not a drop of the node's
        assert [m["stamp_s"] for m in got["tracks"][:2]] == [pytest.approx(0.05), pytest.approx(0.9)]
        assert detector.calls == 2 and node.stats.frames_processed == 2 and node.stats.pairs_received == 2
        assert node.stats.drops["superseded"] == 0 and node.stats.drops["unpaired"] == 0
        last = got["tracks"][1]
        assert len(last["tracks"]) == 1 and last["tracks"][0]["position"][0] == pytest.approx(3.0, abs=0.01)
        assert got["tokens"][0]["tokens"][0]["class_name"] == "person"
        assert got["markers"][-1].markers[0].action == Marker.DELETEALL and len(got["markers"][-1].markers) >= 2
        # camera info is decoded only when it changes: a new calibration, then a bad one, then a good one again
        front = node.cameras["front"]
        for k, check in (([60.0, 0, 32, 0, 60.0, 24, 0, 0, 1], lambda: front.intrinsics and front.intrinsics.fx == 60.0),
                         ([0.0, 0, 32, 0, 60.0, 24, 0, 0, 1],
                          lambda: front.intrinsics is None and "camera info rejected" in front.info_problem),
                         ([50.0, 0, 32, 0, 50.0, 24, 0, 0, 1], lambda: front.intrinsics and front.intrinsics.fx == 50.0)):
            def published_and_seen(k=k, check=check):
                pubs["info"].publish(CameraInfo(width=64, height=48, k=k))
                return check()
            wait_until(published_and_seen, 10.0, interval_s=0.05, what=f"the node to take camera info K={k}")
    finally:
        detector.release.set()
        node.close()
        ex.shutdown()
        spinner.join(5.0)
        node.destroy_node()
        io.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.model
def test_a_camera_clock_ahead_makes_no_tracks_and_frame_id_mismatches_are_warned(model, graph):
    """Images stamped 5 s ahead of the node clock (a camera computer whose clock leads) are dropped as
    ``stamped_ahead``, named in diagnostics: no tracks come from them, so the supervisor's perception input
    goes stale within its timeout. Depth in another frame than colour, and odometry whose child frame is not
    ``ros.base_frame_id``, are each warned once, naming both frames."""
    listener, start_graph = graph
    node, pub = start_graph("--loop", "--duration", "60", "--depth-frame-id", "camera_depth_optical_frame",
                            "--odom-child-frame-id", "base_footprint")
    mode = listener.node.create_publisher(String, "/standin/camera_mode", ros_io.STATE_QOS)
    _event(pub, "start", 45)
    wait_until(lambda: len(listener.tracks) >= 5, 30.0, what="tracks from frames stamped on time")
    mode.publish(String(data="camera_ahead"))
    switched = _event(pub, "mode", 10)["t"]

    def ahead_reported():
        return next((d for d in reversed(listener.diagnostics) if int(d.get("dropped.stamped_ahead", 0)) >= 5), None)
    report = wait_until(ahead_reported, 20.0, what="diagnostics counting frames stamped ahead")
    assert "colour image stamped 5.0 s ahead of this clock" in report["last.stamped_ahead"], report
    # no tracks message carries a stamp from the camera's leading clock
    assert not [m["stamp_s"] for m in listener.tracks if m["stamp_s"] > switched + 1.0]
    logged = "\n".join(node.lines)
    for text in ("depth image has frame_id 'camera_depth_optical_frame', expected 'camera_color_optical_frame'",
                 "odometry has frame_id 'base_footprint', expected 'base_link' (ros.base_frame_id)"):
        assert logged.count(text) == 1, (text, node.output())
    assert "odometry has frame_id 'base_footprint'" in listener.diagnostics[-1]["frame_id_warning"] \
        or "depth image" in listener.diagnostics[-1]["frame_id_warning"]


@pytest.mark.model
def test_a_bgra8_camera_with_a_tenth_of_a_millimetre_depth_unit_sees_the_person_at_its_true_range(model, graph):
    """``camera.depth_unit_m`` reaches the lexical step: 16UC1 counts of 0.1 mm give the true range (with 1 mm
    it would be ten times too far, beyond the camera's 6 m), and a bgra8 colour image is read."""
    listener, start_graph = graph
    node, pub = start_graph("--encoding", "bgra8", "--depth-unit-m", "0.0001", "--person-speed", "1.0",
                            "--start-range", "5.5", "--end-range", "3.2",
                            config_extra="  depth_unit_m: 0.0001\n")
    start = _event(pub, "start", 45)
    done = _event(pub, "done", 20)
    frame = codec.decode_frame(_last_frame(listener, start, done, node))
    confirmed = [t for t in frame.tracks if t.state is TrackState.CONFIRMED and t.class_name == "person"]
    assert len(confirmed) == 1, frame.tracks
    person_x = start["start_range_m"] - 1.0 * (frame.stamp_s - start["t0"])
    assert confirmed[0].position[0] == pytest.approx(person_x, abs=0.25), (confirmed[0], person_x)

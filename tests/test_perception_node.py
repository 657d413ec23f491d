"""The perception node over a real DDS graph: three processes (camera publisher, node, this test listening).

The publisher (sim.ros_camera_publisher) renders the astronaut billboard walking at the camera at a known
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
from supervisor import ros_io  # noqa: E402
from ros_harness import RosProcess, new_domain_id, ros_env, wait_until  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.model, pytest.mark.timeout(90)]

MODEL = os.environ.get("DEEPSPATIAL_MODEL")
PERSON_SPEED_MPS, ROBOT_SPEED_MPS, RATE_HZ = 1.0, 0.2, 15.0


@pytest.fixture(autouse=True)
def _need_model():
    if not MODEL:
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it from ../shared/models/yolox_nano)")
    if not os.path.isfile(MODEL):
        pytest.skip(f"DEEPSPATIAL_MODEL={MODEL} is not a file")


class Listener:
    """This process's side of the graph: collects tracks messages and the node's diagnostics."""

    def __init__(self, domain_id: int):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("perception_test_listener", context=self.context)
        self.tracks: list[dict] = []
        self.diagnostics: list[dict] = []
        self._lock = threading.Lock()
        self.node.create_subscription(String, "/deepspatial/tracks", self._on_tracks, ros_io.DATA_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, ros_io.DATA_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_tracks(self, msg):
        with self._lock:
            self.tracks.append(json.loads(msg.data))

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == "deepspatial_perception":
                d = {kv.key: kv.value for kv in st.values}
                d["_level"], d["_message"] = st.level[0], st.message
                with self._lock:
                    self.diagnostics.append(d)

    def tracks_at(self, stamp_s: float):
        with self._lock:
            return next((m for m in self.tracks if abs(m["stamp_s"] - stamp_s) < 1e-4), None)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(5)


@pytest.fixture
def graph(tmp_path):
    """A fresh domain, this process listening, and a way to start the node and the publisher in it."""
    domain = new_domain_id()
    env = ros_env(domain, ROS_LOG_DIR=str(tmp_path / "ros_log"))
    cfg = tmp_path / "perception.yaml"
    cfg.write_text("ros:\n  diagnostics_period_s: 0.25\ncamera:\n  translation_m: [0.0, 0.0, 0.5]\n")
    listener = Listener(domain)
    procs = []

    def start(*publisher_args):
        node = RosProcess(["-m", "supervisor.perception_node", "--config", str(cfg)], env, name="perception node")
        pub = RosProcess(["-m", "sim.ros_camera_publisher", "--rate", str(RATE_HZ), "--camera-height", "0.5",
                          *publisher_args], env, name="camera publisher")
        procs.extend([pub, node])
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


def test_walking_person_is_one_confirmed_track_at_its_true_speed_with_predictions(graph):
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
    assert set(msg["timings_ms"]) == {"detector", "lexical", "tracking", "prediction", "total"}
    # the node reports itself, and stops cleanly on SIGTERM
    wait_until(lambda: any(int(d["frames_processed"]) >= 10 for d in listener.diagnostics), 5.0,
               what="diagnostics counting the processed frames")
    assert node.stop(signal.SIGTERM) == 0, node.output()
    assert any("perception node stopped" in line for line in node.lines), node.output()


def test_malformed_frames_are_dropped_with_reasons_and_good_frames_still_processed(graph):
    listener, start_graph = graph
    node, pub = start_graph("--scenario", "malformed", "--phase-frames", "5", "--frames", "20",
                            "--person-speed", "1.0", "--start-range", "5.5", "--end-range", "3.5")
    start = _event(pub, "start", 45)
    done = _event(pub, "done", 20)
    events = [json.loads(s) for s in list(pub.lines) if s.startswith("{")]
    phases = {e["name"]: e["first_stamp"] for e in events if e["event"] == "phase"}
    assert list(phases) == ["no_camera_info", "mono8_colour", "size_mismatch", "truncated_colour", "8uc1_depth",
                            "stale_stamp", "good"]
    msg = _last_frame(listener, start, done, node)
    assert node.proc.poll() is None, node.output()                 # survived every bad frame
    # only good frames made tracks, and they made a confirmed person
    assert all(m["stamp_s"] >= phases["good"] - 1e-6 for m in listener.tracks)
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
    assert int(report["dropped.bad_colour_image"]) >= 2               # mono8 and truncated
    assert any(d["_level"] >= 1 and "dropped" in d["_message"] for d in listener.diagnostics)
    # each kind of problem is logged, once: five bad frames of a kind within the 5 s log period
    logged = "\n".join(node.lines)
    for text in ("unsupported colour encoding 'mono8'", *expected.values()):
        assert logged.count(text) == 1, (text, node.output())

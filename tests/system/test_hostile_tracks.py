"""Hostile tracks messages over a real DDS graph (issue 28): a track id of 2**63, 200,000 timings_ms keys and a
5 MB class name reach the real supervisor node on the tracks topic; each is refused as malformed (diagnostics
say so), nothing of them is kept, and the next event is logged in the real SQLite file. A log that is down
is an ERROR in /diagnostics. One process: the node and a probe node in one rclpy context, spun by a thread."""
from __future__ import annotations

import json
import threading

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from perception import codec  # noqa: E402
from perception.types import Frame, RobotState, Track, TrackState  # noqa: E402
from testbed.ros_harness import new_domain_id, wait_until  # noqa: E402


def _message(**change) -> str:
    track = Track(3, "person", True, True, TrackState.CONFIRMED, (4.0, 0.0), (-1.0, 0.0), (0.0, 0.0),
                  (0.1, 0.0, 0.0, 0.1), 5, 0, 1.0, 10.0)
    d = codec.encode_frame(Frame(10.0, (), (track,), (), RobotState(0.0, 0.0, 0.0, 0.0, 0.0, 10.0),
                                 {"total": 3.0}))
    for key, value in change.items():
        (d["tracks"][0] if key in ("id", "class_name") else d)[key] = value
    return json.dumps(d)


@pytest.fixture
def graph(tmp_path):
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from supervisor.config import Config, merge
    from supervisor.build import build_service
    from supervisor.ros import ros_io
    from supervisor.ros.supervisor_node import SupervisorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id(), signal_handler_options=SignalHandlerOptions.NO)
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "events.sqlite")}, "api": {"enabled": False},
                           "ros": {"diagnostics_period_s": 0.2}, "recording": {"enabled": False}})
    service = build_service(cfg)
    service.start()
    node = SupervisorNode(cfg, service, context=ctx)
    probe = rclpy.create_node("hostile_probe", context=ctx)
    diagnostics: list = []
    lock = threading.Lock()

    def on_diag(msg):
        with lock:
            diagnostics.append(msg.status[0])

    probe.create_subscription(DiagnosticArray, "/diagnostics", on_diag, ros_io.DATA_QOS)
    pub = probe.create_publisher(String, "/" + cfg.ros.tracks_topic, ros_io.DATA_QOS)
    ex = MultiThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(probe)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()

    def latest():
        with lock:
            return diagnostics[-1] if diagnostics else None

    try:
        wait_until(lambda: pub.get_subscription_count() and latest() is not None, 20.0, what="the graph matched")
        yield node, service, pub, latest
    finally:
        ex.shutdown(timeout_sec=2.0)
        spinner.join(5)
        node.destroy_node()
        probe.destroy_node()
        service.close()
        rclpy.shutdown(context=ctx)


def _value(status, key: str) -> str:
    return next(kv.value for kv in status.values if kv.key == key)


def test_hostile_tracks_are_refused_and_the_next_event_is_logged(graph):
    node, service, pub, latest = graph
    hostile = [(_message(id=2**63), "id: an integer outside"),
               (_message(timings_ms={f"stage{i}": 1.0 for i in range(200_000)}), "200000 timings_ms entries"),
               (_message(class_name="x" * (5 * 1024 * 1024)), "class_name: 5242880 characters")]
    for n, (text, says) in enumerate(hostile, 1):
        pub.publish(String(data=text))
        wait_until(lambda: latest() is not None and int(_value(latest(), "malformed_tracks")) >= n, 30.0,
                   what=f"hostile message {n} reported as malformed")
        assert says in _value(latest(), "last_problem"), _value(latest(), "last_problem")
    st = service.status()
    assert len(st.frame_timings_ms) <= codec.MAX_TIMINGS and not service.tracks(), st.frame_timings_ms
    service.reset()                                       # the next event: an operator reset, on record
    assert service.events.flush(10.0)
    resets = service.history.query(kind="reset")
    assert len(resets) == 1 and service.events.health()["writable"], resets
    pub.publish(String(data=_message()))                  # a good message after them is decided on
    wait_until(lambda: service.tracks(), 10.0, what="the good message's track")
    assert service.tracks()[0]["id"] == 3


def test_a_log_that_is_down_is_an_error_in_diagnostics(graph):
    node, service, pub, latest = graph
    wait_until(lambda: latest() is not None and _value(latest(), "events_writable") == "True", 10.0,
               what="a diagnostics report with the log writable")
    service.events.close()                                 # the writer is gone: nothing is on record now
    wait_until(lambda: _value(latest(), "events_writable") == "False", 10.0, what="the log reported down")
    status = latest()
    assert status.level == bytes([2]) and "event log is not writable" in status.message, status

"""The receiving node's wait loop (supervisor/ros/input_node.py) on a real rclpy graph: every message to its
callback in order, subscriptions added and removed while it waits, a callback's bug said loudly, and close."""
from __future__ import annotations

import threading

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from supervisor.ros import ros_io  # noqa: E402
from supervisor.ros.input_node import InputNode  # noqa: E402
from testbed.ros_harness import new_domain_id, wait_until  # noqa: E402

# best effort, but deep enough that a burst published at once is all delivered in-process
QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)


@pytest.fixture
def graph():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id(), signal_handler_options=SignalHandlerOptions.NO)
    parent = rclpy.create_node("input_parent", context=ctx)
    io = rclpy.create_node("input_publisher", context=ctx)
    logged = []
    parent.get_logger().error = lambda text, **_: logged.append(text)   # what the node would log
    inputs = InputNode(parent, "input_under_test", "ds-test-input")
    yield ctx, parent, io, inputs, logged
    inputs.close()
    io.destroy_node()
    parent.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_every_message_arrives_in_order_on_its_thread_and_an_unsubscribed_topic_stops(graph):
    _, _, io, inputs, _ = graph
    got = {"a": [], "b": []}
    threads = set()

    def on(key):
        def callback(raw):
            threads.add(threading.current_thread().name)
            got[key].append(deserialize_message(raw, String).data)
        return callback

    sub_a = inputs.subscribe(String, "/a", on("a"), QOS, raw=True)
    pub_a, pub_b = io.create_publisher(String, "/a", QOS), io.create_publisher(String, "/b", QOS)
    wait_until(lambda: pub_a.get_subscription_count() == 1, 10.0, what="/a subscribed")
    for k in range(100):
        pub_a.publish(String(data=str(k)))
    wait_until(lambda: len(got["a"]) == 100, 10.0, what="100 messages on /a")
    assert got["a"] == [str(k) for k in range(100)] and threads == {"ds-test-input"}

    inputs.subscribe(String, "/b", on("b"), QOS, raw=True)   # added while the loop waits
    wait_until(lambda: pub_b.get_subscription_count() == 1, 10.0, what="/b subscribed")
    pub_b.publish(String(data="b0"))
    wait_until(lambda: got["b"] == ["b0"], 10.0, what="the first message on /b")

    inputs.unsubscribe(sub_a)
    wait_until(lambda: pub_a.get_subscription_count() == 0, 10.0, what="/a unsubscribed")
    pub_a.publish(String(data="late"))
    pub_b.publish(String(data="b1"))
    wait_until(lambda: got["b"] == ["b0", "b1"], 10.0, what="/b still received")
    assert "late" not in got["a"]


def test_a_callback_that_raises_is_logged_with_its_traceback_and_receiving_stops(graph):
    _, _, io, inputs, logged = graph
    got = []

    def callback(raw):
        got.append(raw)
        raise RuntimeError("a bug in a callback")

    inputs.subscribe(String, "/c", callback, ros_io.SENSOR_QOS, raw=True)
    pub = io.create_publisher(String, "/c", ros_io.SENSOR_QOS)
    wait_until(lambda: pub.get_subscription_count() == 1, 10.0, what="/c subscribed")
    pub.publish(String(data="x"))
    wait_until(lambda: logged, 10.0, what="the error logged")
    assert "input_under_test stopped receiving (RuntimeError)" in logged[0] and "a bug in a callback" in logged[0]
    assert "Traceback" in logged[0] and len(got) == 1
    inputs._thread.join(5.0)
    assert not inputs._thread.is_alive()


def test_close_returns_promptly_while_the_loop_waits_and_an_executor_beside_it_is_unaffected(graph):
    ctx, parent, io, inputs, _ = graph
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(parent)
    got = []
    parent.create_subscription(String, "/d", lambda m: got.append(m.data), QOS)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        pub = io.create_publisher(String, "/d", QOS)
        wait_until(lambda: pub.get_subscription_count() == 1, 10.0, what="/d subscribed")
        pub.publish(String(data="d"))
        wait_until(lambda: got == ["d"], 10.0, what="the parent's own subscription")
        closer = threading.Thread(target=inputs.close)
        closer.start()
        closer.join(3.0)   # the guard condition wakes the wait at once; the wait's own bound is 1 s
        assert not closer.is_alive() and not inputs._thread.is_alive()
    finally:
        ex.shutdown()
        spinner.join(5.0)
    inputs.close = lambda: None   # closed above: the fixture's close has nothing left to do


def test_a_held_subscription_is_not_taken_until_let_go_and_then_poll_takes_only_the_newest(graph):
    """``when`` false: the messages stay in the reader (depth 1: the newest replaces the others there) while
    an ordinary subscription on the same topic gets every one; once ``when`` is true, ``poll`` returns after
    the loop took what the held reader has."""
    _, _, io, inputs, _ = graph
    depth_1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    wanted = threading.Event()
    held, every = [], []
    inputs.subscribe(String, "/h", lambda raw: held.append(deserialize_message(raw, String).data), depth_1,
                     raw=True, when=wanted.is_set)
    inputs.subscribe(String, "/h", lambda raw: every.append(deserialize_message(raw, String).data), QOS, raw=True)
    pub = io.create_publisher(String, "/h", QOS)
    wait_until(lambda: pub.get_subscription_count() == 2, 10.0, what="/h subscribed twice")
    for k in (1, 2, 3):
        pub.publish(String(data=str(k)))
    wait_until(lambda: every == ["1", "2", "3"], 10.0, what="the ordinary subscription to get all three")
    assert inputs.poll(5.0) and held == []   # polled while held: still nothing taken
    wanted.set()
    assert inputs.poll(5.0)
    assert held == ["3"]

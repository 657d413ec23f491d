"""The receiving node's wait loop (supervisor/ros/input_node.py) on a real rclpy graph: every message to its
callback in order, subscriptions added and removed while it waits, a callback's bug said loudly, and close."""
from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from supervisor.ros import ros_io  # noqa: E402
from supervisor.ros.input_node import InputNode, Receiver  # noqa: E402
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


def test_a_subscription_left_to_a_receiver_waits_in_its_reader_until_that_thread_asks(graph):
    """``loop=False``: the loop never takes it (depth 1: the newest replaces the others in the reader) while
    an ordinary subscription on the same topic gets every one; ``Receiver.receive`` takes the newest, on the
    calling thread, and returns 0 after its timeout when nothing is there."""
    _, _, io, inputs, _ = graph
    depth_1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    left, every, threads = [], [], set()

    def on_left(raw):
        threads.add(threading.current_thread().name)
        left.append(deserialize_message(raw, String).data)
    sub = inputs.subscribe(String, "/h", on_left, depth_1, raw=True, loop=False)
    inputs.subscribe(String, "/h", lambda raw: every.append(deserialize_message(raw, String).data), QOS, raw=True)
    pub = io.create_publisher(String, "/h", QOS)
    wait_until(lambda: pub.get_subscription_count() == 2, 10.0, what="/h subscribed twice")
    for k in (1, 2, 3):
        pub.publish(String(data=str(k)))
    wait_until(lambda: every == ["1", "2", "3"], 10.0, what="the ordinary subscription to get all three")
    assert left == []
    receiver = Receiver(inputs)
    try:
        assert receiver.receive([sub], 5.0) == 1 and left == ["3"]
        assert threads == {threading.current_thread().name}
        assert receiver.receive([sub], 0.05) == 0 and left == ["3"]
    finally:
        receiver.close()


def test_a_receiver_takes_what_it_does_not_wait_on_with_what_wakes_it_and_skips_a_destroyed_one(graph):
    """``wait_on``: only those wake the receiver; the others' messages are taken in the same pass, in the
    order given (a camera's info before its images). A wake from another thread ends a wait at once, and a
    subscription destroyed meanwhile is skipped."""
    _, _, io, inputs, _ = graph
    got = []
    quiet = inputs.subscribe(String, "/quiet", lambda raw: got.append(("quiet", deserialize_message(raw, String).data)),
                             QOS, raw=True, loop=False)
    loud = inputs.subscribe(String, "/loud", lambda raw: got.append(("loud", deserialize_message(raw, String).data)),
                            QOS, raw=True, loop=False)
    witness = []   # the loop's own subscription on /quiet: once it has a message, so has the left one
    inputs.subscribe(String, "/quiet", lambda raw: witness.append(deserialize_message(raw, String).data), QOS,
                     raw=True)
    pubs = {name: io.create_publisher(String, f"/{name}", QOS) for name in ("quiet", "loud")}
    wait_until(lambda: pubs["quiet"].get_subscription_count() == 2 and pubs["loud"].get_subscription_count() == 1,
               10.0, what="both subscribed")
    receiver = Receiver(inputs)
    try:
        pubs["quiet"].publish(String(data="q1"))
        wait_until(lambda: witness == ["q1"], 10.0, what="q1 delivered")
        pubs["loud"].publish(String(data="l1"))
        wait_until(lambda: receiver.receive([quiet, loud], 1.0, wait_on={loud}) > 0 and len(got) == 2, 10.0,
                   what="a message on each")
        assert got == [("quiet", "q1"), ("loud", "l1")]   # in the order given, whichever came first
        pubs["quiet"].publish(String(data="q2"))
        wait_until(lambda: witness == ["q1", "q2"], 10.0, what="q2 delivered")
        t0 = time.monotonic()
        assert receiver.receive([quiet, loud], 0.5, wait_on={loud}) == 1   # not woken by /quiet: the whole
        assert time.monotonic() - t0 >= 0.45 and got[-1] == ("quiet", "q2")  # wait, then /quiet's taken

        waker = threading.Timer(0.2, receiver.wake)
        waker.start()
        t0 = time.monotonic()
        assert receiver.receive([quiet, loud], 10.0) == 0
        assert time.monotonic() - t0 < 5.0   # woken, not timed out
        waker.join()

        inputs.unsubscribe(quiet)
        pubs["loud"].publish(String(data="l2"))
        wait_until(lambda: receiver.receive([quiet, loud], 1.0) > 0, 10.0, what="/loud after /quiet was destroyed")
        assert got[-1] == ("loud", "l2")
    finally:
        receiver.close()

"""A node that only receives: its subscriptions served by one wait loop on a thread of its own.

Why not an rclpy executor: at ~150 messages a second per camera (colour, depth, camera info, odometry at
twice the frame rate) the executor's Python bookkeeping is most of the cost of receiving. For every message
it rebuilds the wait set from every entity of its nodes, wraps the callback in a Task and coroutine, and
triggers its own guard condition twice, which wakes it a second time. Measured here on small raw messages
from another process at 150 Hz: 0.9 ms of CPU a message on the spinning thread, against 0.16 ms with this
loop (``benchmarks/perception_node_rate.py`` shows the effect on the whole node).

The loop is what the executor does underneath, with nothing else: one ``rcl`` wait set over these
subscriptions and one guard condition, wait, then take every message each ready subscription holds and call
its callback. A subscription may instead be left to a thread of the caller's (``subscribe(..., loop=False)``)
that receives it with a ``Receiver``: the perception worker takes its images itself when it is free for the
next frame, so while it processes they wait in their DDS readers (depth 1: the newest replaces the one before
it, no copy to Python), and a frame costs no hand-over between threads. It uses rclpy's own binding of
``rcl_wait_set_t`` (``rclpy.impl.implementation_singleton``, the module rclpy's executors use); the
subscriptions themselves are ordinary ones made by ``Node.create_subscription``, so names, namespaces,
remappings and QoS are rclpy's.
"""
from __future__ import annotations

import threading
import traceback
from contextlib import ExitStack
from typing import Collection, Optional, Sequence

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from supervisor.process_tuning import name_os_thread

#: Longest wait before the loop looks again at whether it should stop (a guard condition wakes it at once
#: on ``close`` and on the context's shutdown; this only bounds a missed wake-up).
_WAIT_NS = 1_000_000_000


def _take_all(handle, msg_type, raw: bool, callback) -> int:
    """Every message ``handle`` holds, oldest first, each to ``callback``; how many."""
    n = 0
    while (taken := handle.take_message(msg_type, raw)) is not None:
        callback(taken[0])
        n += 1
    return n


class InputNode:
    """The receiving side of a node on the graph: a plain node named ``name`` in ``parent``'s namespace and
    context (it takes the process's remappings) that holds only subscriptions. It has no parameter,
    type-description or logger services, no /rosout and always the system clock (its callbacks read the
    parent's). Callbacks run on the thread ``thread_name`` (the kernel's name for it, so ``top -H`` and the
    benchmark see it) in the order their messages are taken; a callback that raises stops the receiving,
    with the traceback logged on ``parent``'s logger: no more frames, so the supervisor faults."""

    def __init__(self, parent: Node, name: str, thread_name: str) -> None:
        self.node = Node(name, namespace=parent.get_namespace(), context=parent.context,
                         start_parameter_services=False, enable_rosout=False,
                         parameter_overrides=[Parameter("use_sim_time", value=False),
                                              Parameter("start_type_description_service", value=False)])
        self._logger = parent.get_logger()
        self._thread_name = thread_name
        self.context = parent.context
        self._lock = threading.Lock()          # subscribe / unsubscribe against the loop's list of them
        self._subscriptions: tuple = ()
        self._stopping = threading.Event()
        self._wake = GuardCondition(None, None, context=self.context)
        self.context.on_shutdown(self.wake)
        self._thread = threading.Thread(target=self._loop, name=thread_name, daemon=True)
        self._thread.start()

    def subscribe(self, msg_type, topic: str, callback, qos: QoSProfile, raw: bool = False, loop: bool = True):
        """A subscription with no event handler. rclpy gives each two (incompatible QoS, incompatible type),
        each a waitable to poll. These readers are best effort and volatile, which any publisher's QoS
        matches, and Fast DDS does not raise the incompatible-type event (a String publisher on an image
        topic: nothing, measured); a camera that delivers nothing shows in the diagnostics as no frames
        received. ``loop=False``: the input loop leaves it alone; a ``Receiver`` takes its messages, on the
        thread that calls ``receive``."""
        assert qos.reliability == ReliabilityPolicy.BEST_EFFORT and qos.durability == DurabilityPolicy.VOLATILE
        sub = self.node.create_subscription(msg_type, topic, callback, qos, raw=raw,
                                            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        if loop:
            with self._lock:
                self._subscriptions = self._subscriptions + (sub,)
            self.wake()
        return sub

    def unsubscribe(self, sub) -> None:
        """Stop receiving on ``sub`` and destroy it (once the loop, or a ``Receiver``, has let go of it)."""
        with self._lock:
            self._subscriptions = tuple(s for s in self._subscriptions if s is not sub)
        self.wake()
        self.node.destroy_subscription(sub)

    def wake(self) -> None:
        """Make the loop look again at its subscriptions."""
        try:
            self._wake.trigger()
        except Exception:   # already destroyed by close: nothing to wake
            pass

    def _loop(self) -> None:
        name_os_thread(self._thread_name)
        try:
            while self._running():
                with self._lock:
                    subscriptions = self._subscriptions
                self._serve(subscriptions)
        except Exception as err:
            if not self._running():   # shut down under it (SIGINT, close)
                return
            self._logger.error(f"{self.node.get_name()} stopped receiving ({type(err).__name__}):\n"
                               + traceback.format_exc())

    def _running(self) -> bool:
        return not self._stopping.is_set() and self.context.ok()

    def _serve(self, subscriptions: tuple) -> None:
        """Wait on ``subscriptions`` until the set changes: their handles are held meanwhile, so one destroyed
        (``unsubscribe``) is freed only once this lets go of it."""
        with ExitStack() as in_use:
            wake, handles = self._wake.handle, [sub.handle for sub in subscriptions]
            for handle in (self.context.handle, wake, *handles):
                in_use.enter_context(handle)
            by_pointer = {h.pointer: (h, sub.msg_type, sub.raw, sub.callback) for h, sub in zip(handles, subscriptions)}
            wait_set = _rclpy.WaitSet(len(handles), 1, 0, 0, 0, 0, self.context.handle)
            while self._subscriptions is subscriptions and self._running():
                wait_set.clear_entities()
                for handle in handles:
                    wait_set.add_subscription(handle)
                wait_set.add_guard_condition(wake)
                wait_set.wait(_WAIT_NS)
                for pointer in wait_set.get_ready_entities("subscription"):
                    _take_all(*by_pointer[pointer])

    def close(self) -> None:
        self._stopping.set()
        self.wake()
        self._thread.join(timeout=5.0)
        self._wake.destroy()
        self.node.destroy_node()


class Receiver:
    """Receives some of an ``InputNode``'s ``loop=False`` subscriptions on the thread that calls ``receive``:
    no other thread touches them, so their messages stay in the DDS readers until that thread asks. One
    receiver per thread (its wait set is its own)."""

    def __init__(self, inputs: InputNode) -> None:
        self._context = inputs.context
        self._wake = GuardCondition(None, None, context=self._context)
        self._wait_sets: dict[int, object] = {}   # by the number of subscriptions waited on

    def receive(self, subscriptions: Sequence, timeout_s: float, wait_on: Optional[Collection] = None) -> int:
        """Wait up to ``timeout_s`` (0: only look) until one of ``wait_on`` (default: every one of
        ``subscriptions``) holds a message, or ``wake``; then take every message that the ready ones and
        the others of ``subscriptions`` hold, in the order of ``subscriptions`` (a camera's info before its
        images), each to its callback here. How many were taken. A subscription destroyed meanwhile
        (``InputNode.unsubscribe`` from another thread) is skipped."""
        with ExitStack() as in_use:
            live = []
            for sub in subscriptions:
                try:
                    in_use.enter_context(sub.handle)
                except _rclpy.InvalidHandle:   # destroyed: it has nothing more to give
                    continue
                live.append(sub)
            in_use.enter_context(self._context.handle)
            in_use.enter_context(self._wake.handle)
            waited = [sub for sub in live if wait_on is None or sub in wait_on]
            wait_set = self._wait_sets.get(len(waited))
            if wait_set is None:
                wait_set = self._wait_sets[len(waited)] = _rclpy.WaitSet(len(waited), 1, 0, 0, 0, 0,
                                                                         self._context.handle)
            wait_set.clear_entities()
            for sub in waited:
                wait_set.add_subscription(sub.handle)
            wait_set.add_guard_condition(self._wake.handle)
            wait_set.wait(max(0, int(timeout_s * 1e9)))
            ready = set(wait_set.get_ready_entities("subscription"))
            return sum(_take_all(sub.handle, sub.msg_type, sub.raw, sub.callback) for sub in live
                       if sub.handle.pointer in ready or (wait_on is not None and sub not in wait_on))

    def wake(self) -> None:
        """End a ``receive`` that waits, at once (another thread: unsubscribing, closing)."""
        try:
            self._wake.trigger()
        except Exception:   # already destroyed by close
            pass

    def close(self) -> None:
        self._wake.destroy()

"""A node that only receives: its subscriptions served by one wait loop on a thread of its own.

Why not an rclpy executor: at ~150 messages a second per camera (colour, depth, camera info, odometry at
twice the frame rate) the executor's Python bookkeeping is most of the cost of receiving. For every message
it rebuilds the wait set from every entity of its nodes, wraps the callback in a Task and coroutine, and
triggers its own guard condition twice, which wakes it a second time. Measured here on small raw messages
from another process at 150 Hz: 0.9 ms of CPU a message on the spinning thread, against 0.16 ms with this
loop (``benchmarks/perception_node_rate.py`` shows the effect on the whole node).

The loop is what the executor does underneath, with nothing else: one ``rcl`` wait set over these
subscriptions and one guard condition, wait, then take every message each ready subscription holds and call
its callback. A subscription may be *held* (``subscribe(..., when=...)``): left out of the wait set while
``when()`` is false, its messages wait in the DDS reader, where a newer one replaces an older one with no copy
to Python; ``poll`` takes what the held ones have once they are let go. The perception node holds its images
while its worker is busy, so a frame the worker would never process is never copied out. It uses rclpy's own
binding of ``rcl_wait_set_t`` (``rclpy.impl.implementation_singleton``, the module rclpy's executors use);
the subscriptions themselves are ordinary ones made by ``Node.create_subscription``, so names, namespaces,
remappings and QoS are rclpy's.
"""
from __future__ import annotations

import threading
import traceback
from contextlib import ExitStack
from typing import Callable, Optional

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
        self._context = parent.context
        self._lock = threading.Lock()          # subscribe / unsubscribe against the loop's list of them
        self._subscriptions: tuple = ()
        self._when: dict = {}                  # subscription -> its predicate, for the held ones
        self._polled = threading.Condition()   # poll() against the loop's passes
        self._poll_wanted = False
        self._polls_done = 0
        self._stopping = threading.Event()
        self._wake = GuardCondition(None, None, context=self._context)
        self._context.on_shutdown(self.wake)
        self._thread = threading.Thread(target=self._loop, name=thread_name, daemon=True)
        self._thread.start()

    def subscribe(self, msg_type, topic: str, callback, qos: QoSProfile, raw: bool = False,
                  when: Optional[Callable[[], bool]] = None):
        """A subscription with no event handler. rclpy gives each two (incompatible QoS, incompatible type),
        each a waitable to poll. These readers are best effort and volatile, which any publisher's QoS
        matches, and Fast DDS does not raise the incompatible-type event (a String publisher on an image
        topic: nothing, measured); a camera that delivers nothing shows in the diagnostics as no frames
        received. ``when``: the subscription is waited on only while ``when()`` is true (read at each wake-up;
        call ``wake`` or ``poll`` after it turns true)."""
        assert qos.reliability == ReliabilityPolicy.BEST_EFFORT and qos.durability == DurabilityPolicy.VOLATILE
        sub = self.node.create_subscription(msg_type, topic, callback, qos, raw=raw,
                                            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        with self._lock:
            if when is not None:
                self._when[sub] = when
            self._subscriptions = self._subscriptions + (sub,)
        self.wake()
        return sub

    def unsubscribe(self, sub) -> None:
        """Stop receiving on ``sub`` and destroy it (once the loop has let go of it)."""
        with self._lock:
            self._subscriptions = tuple(s for s in self._subscriptions if s is not sub)
            self._when.pop(sub, None)
        self.wake()
        self.node.destroy_subscription(sub)

    def poll(self, timeout_s: float) -> bool:
        """Wake the loop and wait until it has taken, without waiting for more, every message its
        subscriptions hold, the held ones included whose ``when()`` is true now. False if that did not happen
        within ``timeout_s`` (the loop stopped, or a callback is slow)."""
        with self._polled:
            target = self._polls_done + 1
            self._poll_wanted = True
            self.wake()
            return self._polled.wait_for(lambda: self._polls_done >= target or not self._thread.is_alive(),
                                         timeout_s) and self._polls_done >= target

    def wake(self) -> None:
        """Make the loop look again at its subscriptions and their ``when``."""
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
        return not self._stopping.is_set() and self._context.ok()

    def _serve(self, subscriptions: tuple) -> None:
        """Wait on ``subscriptions`` until the set changes: their handles are held meanwhile, so one destroyed
        (``unsubscribe``) is freed only once this lets go of it."""
        with ExitStack() as in_use:
            wake, handles = self._wake.handle, [sub.handle for sub in subscriptions]
            for handle in (self._context.handle, wake, *handles):
                in_use.enter_context(handle)
            by_pointer = {h.pointer: (h, sub.msg_type, sub.raw, sub.callback) for h, sub in zip(handles, subscriptions)}
            held = [(h, self._when.get(sub)) for h, sub in zip(handles, subscriptions)]
            wait_set = _rclpy.WaitSet(len(handles), 1, 0, 0, 0, 0, self._context.handle)
            while self._subscriptions is subscriptions and self._running():
                with self._polled:   # read before the predicates: a poll sees what its caller let go
                    polling, self._poll_wanted = self._poll_wanted, False
                wait_set.clear_entities()
                for handle, when in held:
                    if when is None or when():
                        wait_set.add_subscription(handle)
                wait_set.add_guard_condition(wake)
                wait_set.wait(0 if polling else _WAIT_NS)
                for pointer in wait_set.get_ready_entities("subscription"):
                    handle, msg_type, raw, callback = by_pointer[pointer]
                    while (taken := handle.take_message(msg_type, raw)) is not None:   # all it holds, oldest first
                        callback(taken[0])
                if polling:
                    with self._polled:
                        self._polls_done += 1
                        self._polled.notify_all()

    def close(self) -> None:
        self._stopping.set()
        self.wake()
        self._thread.join(timeout=5.0)
        self._wake.destroy()
        self.node.destroy_node()

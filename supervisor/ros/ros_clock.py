"""The node's clock as the ``() -> seconds`` callable the ROS-free core is given (SupervisorService, its machine
and its event log), so every timeout, watchdog and stamp comparison runs on ROS time: the system clock, or
``/clock`` (rosgraph_msgs/Clock) under ``use_sim_time``. A jump back (a bag looping, a simulator restarting)
is reported, so the core can forget stamps that now lie in the future.
"""
from __future__ import annotations

import time
from typing import Callable, Optional

from rclpy.clock import Clock, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node

#: A step back smaller than this is jitter between /clock publishers, not a restart.
JUMP_BACK_S = 0.1


def seconds(clock: Clock) -> float:
    return clock.now().nanoseconds * 1e-9


class NodeTime:
    """Seconds on a node's clock, usable before the node exists.

    The service is built before its node (the node needs it), so until ``bind`` this reads what the node's
    clock will read at first: 0 under ``use_sim_time`` (no /clock yet), the system clock otherwise.
    """

    def __init__(self, use_sim_time: bool = False) -> None:
        self._clock: Optional[Clock] = None
        self._sim = use_sim_time

    def bind(self, clock: Clock) -> None:
        self._clock = clock

    def __call__(self) -> float:
        if self._clock is None:
            return 0.0 if self._sim else time.time()
        return seconds(self._clock)


def on_jump_back(node: Node, callback: Callable[[str], None]):
    """Call ``callback(reason)`` when the node's clock steps back, or switches between system and ROS time.
    Returns the handle, which must be kept (the handler lives as long as it does)."""

    def post(jump: TimeJump) -> None:
        if jump.clock_change.name in ("ROS_TIME_ACTIVATED", "ROS_TIME_DEACTIVATED"):
            callback(f"clock source changed ({jump.clock_change.name.lower()})")
        elif jump.delta.nanoseconds < 0:
            callback(f"clock went back {-jump.delta.nanoseconds * 1e-9:.3f} s")

    threshold = JumpThreshold(min_forward=None, min_backward=Duration(seconds=-JUMP_BACK_S), on_clock_change=True)
    return node.get_clock().create_jump_callback(threshold, post_callback=post)

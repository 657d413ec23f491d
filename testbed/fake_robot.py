"""A robot around a supervisor process, in the test's own node: odometry, tracks (no objects) and navigation
commands out, ``cmd_vel`` and the supervisor's state in. Names are relative to ``ns`` (``""``: the root),
stamps come from ``now()`` (the wall clock, or a simulated clock the test publishes on ``/clock``).
"""
from __future__ import annotations

import copy
import json
import threading
import time
from typing import Callable, Optional

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from perception import codec
from perception.types import Frame, RobotState
from supervisor.ros import ros_io
from testbed.ros_harness import BackgroundNode, wait_until

#: The state topic as a monitor that wants every transition reads it: the writer's latched depth 1 (the current
#: state for a late joiner), but a deep reader history, so a brief state (a fault cleared by the next tick) is
#: not superseded while this process's executor is starved (two CPU hogs).
STATE_LOG_QOS = copy.copy(ros_io.STATE_QOS)
STATE_LOG_QOS.depth = 100

VX = 0.3


class SimClock:
    """Simulated seconds running at ``rate`` x the wall clock from ``start_s``, published on /clock."""

    def __init__(self, node, rate: float, start_s: float = 1000.0, period_s: float = 0.01) -> None:
        self.rate, self._start_s, self._wall0 = rate, start_s, time.monotonic()
        self._pub = node.create_publisher(Clock, "/clock", 10)
        node.create_timer(period_s, self._tick)

    def __call__(self) -> float:
        return self._start_s + self.rate * (time.monotonic() - self._wall0)

    def _tick(self) -> None:
        m = Clock()
        ros_io.s_to_stamp(self(), m.clock)
        self._pub.publish(m)


class FakeRobot:
    def __init__(self, domain: int, ns: str = "", now: Optional[Callable[[], float]] = None,
                 sim_rate: Optional[float] = None, name: str = "fake_robot") -> None:
        self._bg = BackgroundNode(name, domain)
        n = self.node = self._bg.node
        self.clock = SimClock(n, sim_rate) if sim_rate else None
        self.now = now or self.clock or time.time
        self.odom_on = self.tracks_on = self.cmd_on = True
        self.odom_ahead_s = self.tracks_ahead_s = 0.0   # a sender whose clock runs ahead by this much
        self.last_cmd_s: Optional[float] = None          # wall monotonic of the last command published
        self.last_odom_s: Optional[float] = None
        self.outputs: list[tuple[float, float]] = []   # (wall monotonic, linear.x) of each cmd_vel
        self.sent: dict[str, list[float]] = {"odometry": [], "tracks": []}   # wall monotonic of each publish
        self.states: list[dict] = []
        self._lock = threading.Lock()
        p = ns.rstrip("/") + "/" if ns else ""
        self.odom_pub = n.create_publisher(Odometry, p + "odom", ros_io.DATA_QOS)
        self.tracks_pub = n.create_publisher(String, p + "deepspatial/tracks", ros_io.DATA_QOS)
        self.cmd_pub = n.create_publisher(Twist, p + "cmd_vel_smoothed", ros_io.COMMAND_QOS)
        n.create_subscription(Twist, p + "cmd_vel", self._on_cmd, ros_io.COMMAND_QOS)
        n.create_subscription(String, p + "deepspatial/state", self._on_state, STATE_LOG_QOS)
        n.create_timer(0.02, self._odom)
        n.create_timer(1 / 15, self._tracks)
        n.create_timer(0.05, self._command)

    def _on_cmd(self, m: Twist) -> None:
        with self._lock:
            self.outputs.append((time.monotonic(), m.linear.x))

    def _on_state(self, m: String) -> None:
        with self._lock:
            self.states.append(json.loads(m.data))

    def _odom(self) -> None:
        if not self.odom_on:
            return
        m = Odometry()
        t = self.now() + self.odom_ahead_s
        ros_io.s_to_stamp(t, m.header.stamp)
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        m.pose.pose.orientation.w = 1.0
        self.odom_pub.publish(m)
        self.last_odom_s = t
        with self._lock:
            self.sent["odometry"].append(time.monotonic())

    def _tracks(self) -> None:
        if self.tracks_on:
            t = self.now() + self.tracks_ahead_s
            frame = Frame(stamp_s=t, tokens=(), tracks=(), forecasts=(), robot=RobotState(0.0, 0.0, 0.0, 0.0, 0.0, t))
            self.tracks_pub.publish(String(data=json.dumps(codec.encode_frame(frame))))
            with self._lock:
                self.sent["tracks"].append(time.monotonic())

    def _command(self) -> None:
        if self.cmd_on:
            m = Twist()
            m.linear.x = VX
            self.cmd_pub.publish(m)
            self.last_cmd_s = time.monotonic()

    def state(self, name: str, start: int = 0, timeout_s: float = 20.0) -> tuple[int, dict]:
        """The first state message at index >= ``start`` named ``name``: (index, message)."""
        def find():
            with self._lock:
                return next(((i, s) for i, s in enumerate(self.states) if i >= start and s["state"] == name), None)
        return wait_until(find, timeout_s, what=f"state {name!r}; seen {[s['state'] for s in self.states]}")

    def longest_gap_s(self, stream: str, since_wall_s: float) -> float:
        """The longest wait between two of this stand-in's own ``stream`` publishes ("odometry" or
        "tracks") since ``since_wall_s``, up to now: a starved test process shows here, not in the product."""
        with self._lock:
            times = [t for t in self.sent[stream] if t >= since_wall_s] + [time.monotonic()]
        return max((b - a for a, b in zip(times, times[1:])), default=0.0)

    def outputs_since(self, wall_s: float) -> list[float]:
        with self._lock:
            return [v for t, v in self.outputs if t >= wall_s]

    def first_output_since(self, wall_s: float, value: float) -> Optional[float]:
        """When (wall monotonic) the first ``value`` on cmd_vel arrived at or after ``wall_s``; None if none yet."""
        with self._lock:
            return next((t for t, v in self.outputs if t >= wall_s and v == value), None)

    def close(self) -> None:
        self._bg.close()

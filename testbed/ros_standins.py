"""Stand-ins for the robot around the supervisor on a real DDS graph: a navigation stack, a base, a relay.

``nav``: publishes commands at ``--rate`` Hz on ``cmd_vel_smoothed`` (Twist, or TwistStamped with
``--stamped``, stamped with the publish time). Message ``seq`` carries ``linear.x = vx + seq * 1e-6`` so
every output can be traced to the input it answers; each publish prints ``{"pub": seq, "t": wall_s}``. A
String on ``--mode-topic`` (transient-local) switches it: ``run``, ``silent`` (publish nothing) or ``nan``
(linear.x NaN).
``base``: records ``cmd_vel``, one line per message: ``{"t": wall_s, "v": [6 components], "stamp": s}``.
``relay``: republishes ``cmd_vel_smoothed`` on ``cmd_vel`` unchanged (the baseline of the latency benchmark).

Run: ``python -m testbed.ros_standins nav|base|relay [--stamped] ...``; stops on SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Optional

from testbed.json_lines import say

FASTDDS_PROFILE = Path(__file__).resolve().parent.parent / "config" / "fastdds.xml"
SEQ_STEP = 1e-6


def _twist_values(msg, stamped: bool) -> list[float]:
    t = msg.twist if stamped else msg
    return [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]


def build(kind: str, args):
    """The stand-in node of ``kind`` (rclpy already initialised)."""
    from geometry_msgs.msg import Twist, TwistStamped
    from rclpy.node import Node
    from std_msgs.msg import String

    from supervisor.ros import ros_io

    msg_type = TwistStamped if args.stamped else Twist
    node = Node(f"standin_{kind}")
    if kind == "nav":
        pub = node.create_publisher(msg_type, args.cmd_in, ros_io.COMMAND_QOS)
        state = {"mode": "run", "seq": 0}

        def on_mode(m: String) -> None:
            state["mode"] = m.data
            say(mode=m.data, t=time.time())

        def tick() -> None:
            if state["mode"] == "silent":
                return
            seq = state["seq"] = state["seq"] + 1
            m = msg_type()
            t = m.twist if args.stamped else m
            t.linear.x = float("nan") if state["mode"] == "nan" else args.vx + seq * SEQ_STEP
            t.angular.z = args.wz
            now = time.time()
            if args.stamped:
                ros_io.s_to_stamp(now, m.header.stamp)
                m.header.frame_id = "base_link"
            pub.publish(m)
            say(pub=seq, t=now, mode=state["mode"])

        node.create_subscription(String, args.mode_topic, on_mode, ros_io.STATE_QOS)
        node.create_timer(1.0 / args.rate, tick)
    elif kind == "base":
        def on_cmd(m) -> None:
            now = time.time()
            stamp = ros_io.stamp_to_s(m.header.stamp) if args.stamped else None
            say(t=now, v=_twist_values(m, args.stamped), stamp=stamp)

        node.create_subscription(msg_type, args.cmd_out, on_cmd, ros_io.COMMAND_QOS)
    elif kind == "relay":
        pub = node.create_publisher(msg_type, args.cmd_out, ros_io.COMMAND_QOS)
        node.create_subscription(msg_type, args.cmd_in, pub.publish, ros_io.COMMAND_QOS)
    else:
        raise ValueError(f"unknown stand-in {kind!r}")
    return node


def parse(argv: Optional[list[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m testbed.ros_standins", description=__doc__.splitlines()[0])
    p.add_argument("kind", choices=["nav", "base", "relay"])
    p.add_argument("--stamped", action="store_true", help="TwistStamped instead of Twist")
    p.add_argument("--cmd-in", default="cmd_vel_smoothed", help="what nav publishes / relay reads")
    p.add_argument("--cmd-out", default="cmd_vel", help="what base records / relay writes")
    p.add_argument("--rate", type=float, default=20.0, help="nav: commands per second")
    p.add_argument("--vx", type=float, default=0.3, help="nav: forward speed, m/s")
    p.add_argument("--wz", type=float, default=0.1, help="nav: turn rate, rad/s")
    p.add_argument("--mode-topic", default="/standin/nav_mode")
    return p.parse_args(argv)


def main(argv: Optional[list[str]] = None) -> int:
    args = parse(argv)
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init()
    node = build(args.kind, args)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    say(event="ready", kind=args.kind)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

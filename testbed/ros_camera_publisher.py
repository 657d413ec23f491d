"""A RealSense + odometry stand-in on a real DDS graph: synthetic RGB-D frames of a person walking at the robot.

For the perception node's tests and benchmark. Frames come from ``sim.sensors.camera`` (the astronaut billboard
over a wall) and are rendered before publishing starts, so the publishing loop keeps its rate on a busy
machine. Every stamp comes from one clock: frame k is stamped ``t0 + k / rate_hz`` (t0 = wall time at
start) and published at that wall time; odometry is published at twice the frame rate from the same
clock, the sample for a frame's stamp before that frame.

World (odom) frame: the robot starts at the origin looking along +x and drives at ``--robot-speed``;
the person starts ``--start-range`` m ahead and walks towards -x at ``--person-speed`` (ground speed),
until ``--end-range`` m from the camera; ``--loop`` walks back and forth for ``--duration`` s instead.
The camera sits ``--camera-height`` m above base_link, looking forward (the node's camera config must
agree).

A String on ``--mode-topic`` (transient-local) injects faults from now on: ``run`` (normal), ``silent``
(no images; odometry goes on), ``no_depth`` (colour without depth), ``no_odom`` (images without odometry),
``teleport`` (odometry x jumps by ``--teleport-m`` and stays shifted) or ``clock_back`` (every stamp
``--clock-back-s`` earlier, as when a bag restarts) or ``camera_ahead`` (image and camera-info stamps
``--ahead-s`` later: a camera computer whose clock runs ahead; odometry keeps the true time); ``run``
undoes the last three. Each switch prints
``{"event": "mode", "name", "t"}``.

``--scenario malformed`` first sends frames the node must drop, one kind at a time (no camera info,
yuv422 colour, depth of another size, truncated colour data, 8UC1 depth, stamps older than the
odometry history), then good frames (bgr8 + 32FC1). Progress is printed as JSON lines:
``{"event": "ready"|"start"|"phase"|"done", ...}``.

``--preroll S`` (walk only): S seconds of the first frame and its odometry, stamped before ``t0``, ahead of the
counted stream (``preroll`` event, then ``start``): a fresh Fast DDS writer's first sample can take a third of
a second to leave (334 ms measured here, on the odometry writer), and the frames queued behind it reach a
depth-1 reader as one; a benchmark of the node's rate should not count that start-up.

``--extra-camera PREFIX`` (repeatable, walk only): the same frames, with the same stamps (hardware-synchronised
cameras), also on ``PREFIX/color/image_raw``, ``PREFIX/aligned_depth_to_color/image_raw`` and
``PREFIX/color/camera_info``: several cameras looking at the same person, one odometry.

Run: ``python -m testbed.ros_camera_publisher [--scenario walk|malformed] [--rate 15] ...``
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from testbed.json_lines import say

FASTDDS_PROFILE = Path(__file__).resolve().parent.parent / "config" / "fastdds.xml"


@dataclass(frozen=True)
class Walk:
    """Who is where at time t (s since start): the robot along +x, the person walking at it."""

    person_speed_mps: float = 1.0
    robot_speed_mps: float = 0.0
    start_range_m: float = 6.0
    end_range_m: float = 3.2
    person_height_m: float = 1.7

    @property
    def closing_mps(self) -> float:
        return self.person_speed_mps + self.robot_speed_mps

    @property
    def walk_s(self) -> float:
        return (self.start_range_m - self.end_range_m) / self.closing_mps

    def phase_s(self, t_s: float, loop: bool) -> tuple[float, float]:
        """(time along the walk, direction +1 towards / -1 away); ping-pong when ``loop``."""
        if not loop:
            return min(t_s, self.walk_s), 1.0
        period = 2.0 * self.walk_s
        u = t_s % period
        return (u, 1.0) if u <= self.walk_s else (period - u, -1.0)

    def robot_x(self, t_s: float) -> float:
        return self.robot_speed_mps * t_s

    def person_x(self, t_s: float, loop: bool = False) -> float:
        """Person's odom x; with a moving robot and ``loop`` the range (not the ground path) ping-pongs."""
        u, _ = self.phase_s(t_s, loop)
        return self.robot_x(t_s) + self.start_range_m - self.closing_mps * u


def render_frames(walk: Walk, n: int, rate_hz: float, camera_height_m: float, loop: bool, seed: int = 0):
    """``n`` RgbdFrames (stamped from 0 s) of the walk, as seen from the robot's camera."""
    from sim.sensors.camera import CameraPose, SceneObject, SyntheticCamera

    cam = SyntheticCamera(seed=seed)
    frames = []
    for k in range(n):
        t = k / rate_hz
        person = SceneObject("person", (walk.person_x(t, loop), 0.0, walk.person_height_m / 2.0),
                             walk.person_height_m)
        pose = CameraPose(walk.robot_x(t), 0.0, camera_height_m)
        frames.append(cam.render([person], pose=pose, stamp_s=t))
    return frames


class Publisher:
    """The ROS side: colour, aligned depth, camera info and odometry publishers."""

    def __init__(self, node, args) -> None:
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CameraInfo, Image

        from supervisor.ros import ros_io

        self.node = node
        self.ros_io = ros_io
        self.Image, self.CameraInfo, self.Odometry = Image, CameraInfo, Odometry
        self.color = node.create_publisher(Image, args.color_topic, ros_io.SENSOR_QOS)
        self.depth = node.create_publisher(Image, args.depth_topic, ros_io.SENSOR_QOS)
        self.info = node.create_publisher(CameraInfo, args.info_topic, ros_io.SENSOR_QOS)
        self.odom = node.create_publisher(Odometry, args.odom_topic, ros_io.SENSOR_QOS)
        #: (colour, depth, camera info) publishers of every --extra-camera
        self.extra = [tuple(node.create_publisher(kind, f"{prefix}/{name}", ros_io.SENSOR_QOS) for kind, name in
                            ((Image, "color/image_raw"), (Image, "aligned_depth_to_color/image_raw"),
                             (CameraInfo, "color/camera_info"))) for prefix in args.extra_camera]
        self.depth_frame_id, self.odom_child_frame_id = args.depth_frame_id, args.odom_child_frame_id

    def matched(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in (self.color, self.depth, self.info, self.odom,
                                                              *(q for e in self.extra for q in e)))

    def image(self, array: np.ndarray, encoding: str, stamp_s: float, frame_id: str = "camera_color_optical_frame"):
        msg = self.Image()
        self.ros_io.numpy_to_image(array, encoding, msg)
        self.ros_io.s_to_stamp(stamp_s, msg.header.stamp)
        msg.header.frame_id = frame_id
        return msg

    def publish_info(self, intrinsics, stamp_s: float, publisher=None) -> None:
        k = intrinsics
        msg = self.CameraInfo(width=k.width, height=k.height, distortion_model="plumb_bob",
                              k=[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
                              p=[k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
                              r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], d=[0.0] * 5)
        self.ros_io.s_to_stamp(stamp_s, msg.header.stamp)
        msg.header.frame_id = "camera_color_optical_frame"
        (publisher or self.info).publish(msg)

    def publish_odom(self, stamp_s: float, x: float, v_mps: float) -> None:
        msg = self.Odometry()
        self.ros_io.s_to_stamp(stamp_s, msg.header.stamp)
        msg.header.frame_id, msg.child_frame_id = "odom", self.odom_child_frame_id
        msg.pose.pose.position.x = float(x)
        msg.pose.pose.orientation.w = 1.0
        msg.twist.twist.linear.x = float(v_mps)
        self.odom.publish(msg)


def _say(event: str, **fields) -> None:
    say(event=event, **fields)


# (phase name, frames, what goes wrong) for --scenario malformed; the last phase is the good one.
MALFORMED_PHASES = ("no_camera_info", "yuv422_colour", "size_mismatch", "truncated_colour", "8uc1_depth",
                    "stale_stamp", "good")


def _encoded(rgb: np.ndarray, encoding: str) -> np.ndarray:
    """An HxWx3 RGB frame in ``encoding``'s channel layout (what a camera driver sends)."""
    if encoding == "mono8":
        return np.ascontiguousarray(rgb.mean(axis=2).astype(np.uint8))
    out = rgb[:, :, ::-1] if encoding.startswith("bgr") else rgb
    if encoding.endswith("a8"):
        out = np.dstack([out, np.full(rgb.shape[:2], 255, np.uint8)])
    return np.ascontiguousarray(out)


def _depth_counts(depth_mm: np.ndarray, unit_m: float) -> np.ndarray:
    """Millimetre depth as uint16 counts of ``unit_m`` (0.001: as rendered; 0.0001 reaches 6.5 m at most)."""
    if unit_m == 0.001:
        return depth_mm
    return np.clip(np.round(depth_mm.astype(np.float64) * (0.001 / unit_m)), 0, 65535).astype(np.uint16)


def _malformed(pub: Publisher, frame, phase: str, stamp_s: float) -> tuple:
    """(colour msg, depth msg, send camera info?) for one frame of ``phase``."""
    rgb, depth_mm = frame.color, frame.depth_mm
    if phase == "no_camera_info":
        return pub.image(rgb, "rgb8", stamp_s), pub.image(depth_mm, "16UC1", stamp_s), False
    if phase == "yuv422_colour":
        return pub.image(rgb[:, :, :2], "yuv422", stamp_s), pub.image(depth_mm, "16UC1", stamp_s), True
    if phase == "size_mismatch":
        return pub.image(rgb, "rgb8", stamp_s), pub.image(depth_mm[::2, ::2], "16UC1", stamp_s), True
    if phase == "truncated_colour":
        c = pub.image(rgb, "rgb8", stamp_s)
        c.data = bytes(c.data)[: len(c.data) // 2]
        return c, pub.image(depth_mm, "16UC1", stamp_s), True
    if phase == "8uc1_depth":
        return pub.image(rgb, "rgb8", stamp_s), pub.image((depth_mm // 50).astype(np.uint8), "8UC1", stamp_s), True
    if phase == "stale_stamp":  # 5 s older than the odometry just sent (the history holds 2 s)
        return pub.image(rgb, "rgb8", stamp_s - 5.0), pub.image(depth_mm, "16UC1", stamp_s - 5.0), True
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    return pub.image(bgr, "bgr8", stamp_s), pub.image(depth_mm.astype(np.float32) / 1000.0, "32FC1", stamp_s), True


def run(args) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException

    walk = Walk(args.person_speed, args.robot_speed, args.start_range, args.end_range)
    if args.frames == 0:  # the whole walk, no frame after the person reached --end-range
        args.frames = int(math.floor(walk.walk_s * args.rate + 1e-9)) + 1
    if args.scenario == "malformed":
        per_phase = args.phase_frames
        n_publish = per_phase * (len(MALFORMED_PHASES) - 1) + args.frames
    else:
        n_publish = int(round(args.duration * args.rate)) if args.loop else args.frames
    n_render = min(n_publish, args.frames) if not args.loop else min(n_publish, int(2 * walk.walk_s * args.rate) + 1)
    t_render = time.perf_counter()
    frames = render_frames(walk, max(n_render, 1), args.rate, args.camera_height, args.loop, args.seed)
    render_s = time.perf_counter() - t_render

    rclpy.init()
    node = rclpy.create_node("deepspatial_camera_publisher")
    pub = Publisher(node, args)
    fault = {"mode": "run"}

    def on_mode(m) -> None:
        fault["mode"] = m.data
        _say("mode", name=m.data, t=time.time())

    from std_msgs.msg import String

    node.create_subscription(String, args.mode_topic, on_mode, pub.ros_io.STATE_QOS)
    try:
        deadline = time.monotonic() + args.wait_subscribers
        while not pub.matched():
            if time.monotonic() > deadline:
                _say("error", reason=f"no subscriber on every topic after {args.wait_subscribers} s")
                return 3
            rclpy.spin_once(node, timeout_sec=0.05)
        _say("ready", frames=n_publish, rendered=len(frames), render_s=round(render_s, 2))
        period = 1.0 / args.rate
        preroll = int(round(args.preroll * args.rate)) if args.scenario == "walk" else 0
        t0 = time.time() + preroll * period
        if preroll:
            _say("preroll", frames=preroll, t_begin=t0 - preroll * period)
        sent_frames = sent_odom = 0
        phase = None
        for k in range(-preroll, n_publish):
            if k == 0:   # the counted stream begins: frame 0 is stamped t0
                _say("start", t0=t0, rate_hz=args.rate, person_speed_mps=walk.person_speed_mps,
                     robot_speed_mps=walk.robot_speed_mps, start_range_m=walk.start_range_m,
                     camera_height_m=args.camera_height)
            for half in (0, 1):  # odometry at twice the frame rate, the one at the frame's stamp first
                ts = t0 + (k + 0.5 * half) * period
                _spin_until(node, ts)
                t_rel = ts - t0
                mode = fault["mode"]
                back_s = args.clock_back_s if mode == "clock_back" else 0.0
                if mode != "no_odom":
                    x_jump = args.teleport_m if mode == "teleport" else 0.0
                    pub.publish_odom(ts - back_s, walk.robot_x(t_rel) + x_jump, walk.robot_speed_mps)
                    sent_odom += k >= 0
                if half == 1 or mode == "silent":
                    continue
                frame = frames[_frame_index(max(k, 0), len(frames), args.loop)]   # the pre-roll: the first frame
                stamp = t0 + k * period - back_s + (args.ahead_s if mode == "camera_ahead" else 0.0)
                if args.scenario == "malformed":
                    name = MALFORMED_PHASES[min(k // per_phase, len(MALFORMED_PHASES) - 1)]
                    if name != phase:
                        phase = name
                        _say("phase", name=name, first_stamp=stamp)
                    good_k = k - per_phase * (len(MALFORMED_PHASES) - 1)
                    if name == "good":
                        frame = frames[_frame_index(good_k, len(frames), False)]
                    color, depth, info = _malformed(pub, frame, name, stamp)
                else:
                    color, depth, info = pub.image(_encoded(frame.color, args.encoding), args.encoding, stamp), \
                        pub.image(_depth_counts(frame.depth_mm, args.depth_unit_m), "16UC1", stamp,
                                  pub.depth_frame_id), True
                if info:
                    pub.publish_info(frame.intrinsics, stamp)
                pub.color.publish(color)
                if mode != "no_depth":
                    pub.depth.publish(depth)
                for extra_color, extra_depth, extra_info in pub.extra:
                    pub.publish_info(frame.intrinsics, stamp, extra_info)
                    extra_color.publish(color)
                    extra_depth.publish(depth)
                sent_frames += k >= 0
        # one more odometry sample so the last frame is inside the history, then linger for late readers
        pub.publish_odom(t0 + n_publish * period, walk.robot_x(n_publish * period), walk.robot_speed_mps)
        _say("done", frames=sent_frames, odom=sent_odom + 1, t_end=time.time())
        end = time.monotonic() + args.linger
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _frame_index(k: int, n: int, loop: bool) -> int:
    return k % n if loop else min(k, n - 1)


def _spin_until(node, wall_s: float) -> None:
    """Wait for ``wall_s`` while serving the mode topic."""
    import rclpy

    while (left := wall_s - time.time()) > 0:
        rclpy.spin_once(node, timeout_sec=left)


def parse(argv: Optional[list[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m testbed.ros_camera_publisher", description=__doc__.split("\n")[0])
    p.add_argument("--scenario", choices=("walk", "malformed"), default="walk")
    p.add_argument("--rate", type=float, default=15.0, help="frames per second")
    p.add_argument("--frames", type=int, default=0,
                   help="frames of the walk (good frames for malformed); 0 = as many as the walk lasts")
    p.add_argument("--phase-frames", type=int, default=6, help="frames per malformed phase")
    p.add_argument("--loop", action="store_true", help="walk back and forth for --duration s")
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--person-speed", type=float, default=1.0, help="m/s, ground speed towards the robot")
    p.add_argument("--robot-speed", type=float, default=0.0, help="m/s, forward")
    p.add_argument("--start-range", type=float, default=6.0)
    p.add_argument("--end-range", type=float, default=3.2)
    p.add_argument("--camera-height", type=float, default=0.5, help="m above base_link (camera.translation_m z)")
    p.add_argument("--encoding", choices=("rgb8", "bgr8", "rgba8", "bgra8", "mono8"), default="rgb8")
    p.add_argument("--depth-unit-m", type=float, default=0.001, help="metres per count of the 16UC1 depth image")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--wait-subscribers", type=float, default=20.0, help="s to wait for the node's subscriptions")
    p.add_argument("--linger", type=float, default=0.5, help="s to stay up after the last frame")
    p.add_argument("--preroll", type=float, default=0.0,
                   help="walk: s of frames (the first one, stamped before t0) before the counted stream")
    p.add_argument("--color-topic", default="/camera/camera/color/image_raw")
    p.add_argument("--depth-topic", default="/camera/camera/aligned_depth_to_color/image_raw")
    p.add_argument("--info-topic", default="/camera/camera/color/camera_info")
    p.add_argument("--odom-topic", default="/odom")
    p.add_argument("--extra-camera", action="append", default=[], metavar="PREFIX",
                   help="also publish the frames under this topic prefix (repeatable; see above)")
    p.add_argument("--mode-topic", default="/standin/camera_mode", help="fault injection (see above)")
    p.add_argument("--teleport-m", type=float, default=1.0, help="teleport: odometry x jump, m")
    p.add_argument("--clock-back-s", type=float, default=30.0, help="clock_back: stamps this much earlier, s")
    p.add_argument("--depth-frame-id", default="camera_color_optical_frame", help="walk: the depth image's frame")
    p.add_argument("--odom-child-frame-id", default="base_link", help="odometry's child_frame_id")
    p.add_argument("--ahead-s", type=float, default=5.0, help="camera_ahead: image stamps this much later, s")
    args = p.parse_args(argv)
    if not (math.isfinite(args.rate) and args.rate > 0) or args.frames < 0 or args.person_speed + args.robot_speed <= 0:
        p.error("need --rate > 0, --frames >= 0 and a positive closing speed")
    if args.end_range >= args.start_range:
        p.error("--end-range must be below --start-range")
    return args


def main(argv: Optional[list[str]] = None) -> int:
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    return run(parse(argv))


if __name__ == "__main__":
    sys.exit(main())

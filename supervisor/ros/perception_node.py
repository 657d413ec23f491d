"""The perception ROS 2 node (SPEC 5): RGB-D + odometry in; tokens, tracks, markers and diagnostics out.

A thin adapter (STYLE #2): messages are decoded by ``supervisor.ros.ros_io``, paired by ``FrameSync``, run
through ``perception.frame_processor.FrameProcessor`` and the results encoded by ``perception.codec``;
every decision lives in those pure modules. Colour, depth and camera info use sensor-data QoS; a
colour/depth pair matches when the stamps agree within ``camera.sync_slop_s``.

Threads: the executor thread only receives messages (cheap: push into the pairer, feed odometry) and
publishes diagnostics; one worker thread takes the *newest* pair and runs detector -> lexical ->
tracker -> prediction, so odometry keeps flowing while a frame is processed. A pair replaced before the
worker took it is dropped as ``superseded`` and counted. An image stamped after the newest odometry
waits up to ``ros.odom_wait_s`` for odometry to catch up. Any frame that cannot be used (colour other
than rgb8/bgr8/rgba8/bgra8/mono8, depth other than 16UC1/mono16 (counts of ``camera.depth_unit_m``) and
32FC1 (metres), truncated data, colour/depth/camera-info size mismatch, no camera info, a stamp outside
the odometry history or more than ``ros.max_future_stamp_s`` ahead of the node clock, a failing model)
is dropped, counted under its reason in
``/diagnostics`` and logged at most once per reason every 5 s — never a crash, never a silent stall.

Topics (defaults from ``RosConfig``): in ``/camera/camera/color/image_raw``,
``/camera/camera/aligned_depth_to_color/image_raw``, ``/camera/camera/color/camera_info``, ``/odom``;
out ``/deepspatial/tokens`` and ``/deepspatial/tracks`` (std_msgs/String JSON, reliable depth 10),
``/deepspatial/markers`` (visualization_msgs/MarkerArray), ``/diagnostics`` (DiagnosticArray, one status
named by the node's fully qualified name, ``/deepspatial_perception``, every ``ros.diagnostics_period_s``).
Frame ids are checked, not transformed: depth and camera info must share the colour image's frame, and
odometry's ``child_frame_id`` must be ``ros.base_frame_id``; a mismatch is a warning naming both.

The tracks message (one per processed frame; positions in metres in ``frame_id``, the odom frame,
velocities relative to the ground, angles in radians, stamps in seconds of the camera clock)::

    {"stamp_s": 12.4, "frame_id": "odom",
     "robot": {"x", "y", "yaw", "v_mps", "w_radps", "stamp_s"},          # base pose at the image stamp
     "tracks": [{"id", "class_name", "dynamic", "alive", "state": "tentative|confirmed|lost",
                 "position": [x, y], "velocity": [vx, vy], "accel": [ax, ay],
                 "covariance": [xx, xy, yx, yy], "hits", "misses", "age_s", "last_stamp_s",
                 "hist_peak", "z_m", "moving", "filter_velocity": [vx, vy] | null,
                 "speed_mps", "heading_rad", "accel_mps2"}],
     "forecasts": [{"track_id", "cpa_time_s", "cpa_distance_m", "cpa_collision", "threshold_m",
                    "predictions": [{"track_id", "horizon_s", "position": [x, y], "sigma_m",
                                     "robot_position": [x, y], "distance_m", "collision"}]}],
     "timings_ms": {"detector", "lexical", "tracking", "prediction", "total"},
     "detected": true}      # false: coasted, the detector skipped it (detector.max_rate_hz): no tokens message,
                            # timings {"coast", "prediction"}, tracks moved on from the last detected frame

``perception.codec.decode_frame`` reads it back. The tokens message is
``{"stamp_s", "frame_id", "tokens": [{"class_name", "score", "box": {"cx", "cy", "w", "h"}, "stamp_s",
"position_cam": [x, y, z] | null, "position": [x, y, z] | null, "hist_peak", "hist_sum",
"valid_points"}]}`` (``position_cam`` in the camera optical frame, null without valid depth).

Run alone: ``python -m deepspatial.perception_main [--config FILE] [--ros-args ...]``.
"""
from __future__ import annotations

import json
import threading
import time
import traceback
from typing import Callable, Optional

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from perception import codec
from perception.frame_processor import Drop, DropReason, FrameProcessor
from perception.types import Intrinsics, OdomSample
from supervisor.ros import ros_clock, ros_io
from supervisor.ros.frame_ids import FrameIdCheck
from supervisor.config import Config
from supervisor.ros.frame_sync import FrameSync, Pair
from supervisor.ros.latest import LatestSlot
from supervisor.ros.markers import build_markers
from supervisor.ros.perception_stats import PerceptionStats

NODE_NAME = "deepspatial_perception"
# Odometry comes at 50-200 Hz: a deeper best-effort queue than the sensor profile's 5 so a busy moment
# does not lose samples (best effort matches both reliable and best-effort publishers).
ODOM_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
_WAIT_FOR = (DropReason.NO_ODOMETRY, DropReason.AFTER_ODOMETRY)   # odometry may still come for these


class PerceptionNode(Node):
    """Subscriptions, publishers and the worker thread around one ``FrameProcessor``."""

    #: A plain node processes from the start; a managed one only while active.
    STARTS_ACTIVE = True

    def __init__(self, cfg: Config, processor: FrameProcessor, clock: Optional[Callable[[], float]] = None,
                 **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.cfg = cfg
        self.processor = processor
        # rates, the odometry wait and staleness on the node's clock (ROS time: /clock under use_sim_time)
        node_clock = self.get_clock()
        self._now = clock or (lambda: ros_clock.seconds(node_clock))
        self._frame_id = cfg.ros.odom_frame_id
        self._odom_wait_s = cfg.ros.odom_wait_s
        self._max_future_s = cfg.ros.max_future_stamp_s
        self._base_frame_id = cfg.ros.base_frame_id
        self.frame_ids = FrameIdCheck()
        self._info_frame_id: Optional[str] = None
        self.active = self.STARTS_ACTIVE   # off: images are not paired, so nothing is detected
        self.stats = PerceptionStats(odom_timeout_s=cfg.supervisor.odom_timeout_s)
        self._sync = FrameSync(cfg.camera.sync_slop_s)
        # (pair, received at, the camera's intrinsics when it arrived, or why there were none)
        self._slot: LatestSlot[tuple[Pair, float, Optional[Intrinsics], str]] = LatestSlot()
        self._odom_cond = threading.Condition()
        self._intrinsics: Optional[Intrinsics] = None
        self._info_problem = f"no CameraInfo received on {cfg.ros.camera_info_topic}"
        r = cfg.ros
        self._image_subs: list = []
        if self.active:
            self.subscribe_images(True)
        self.create_subscription(CameraInfo, r.camera_info_topic, self._on_info, ros_io.SENSOR_QOS)
        self.create_subscription(Odometry, r.odom_topic, self._on_odom, ODOM_QOS)
        self._tokens_pub = self.create_publisher(String, r.tokens_topic, ros_io.DATA_QOS)
        self._tracks_pub = self.create_publisher(String, r.tracks_topic, ros_io.DATA_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, r.markers_topic, ros_io.DATA_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", ros_io.DATA_QOS)
        self.create_timer(r.diagnostics_period_s, self._publish_diagnostics)
        self._stopping = threading.Event()
        self._worker = threading.Thread(target=self._work, name="perception-worker", daemon=True)
        self._worker.start()

    # --- executor thread: receive --------------------------------------------------------------------

    def subscribe_images(self, on: bool) -> None:
        """Colour and depth subscriptions on or off (a managed node off while inactive: no image is even
        received, so an inactive node costs next to nothing)."""
        if on and not self._image_subs:
            r = self.cfg.ros
            self._image_subs = [self.create_subscription(Image, r.color_topic, self._on_color, ros_io.SENSOR_QOS),
                                self.create_subscription(Image, r.depth_topic, self._on_depth, ros_io.SENSOR_QOS)]
        elif not on:
            for sub in self._image_subs:
                self.destroy_subscription(sub)
            self._image_subs = []

    def _on_color(self, msg: Image) -> None:
        if self.active:
            self._paired(self._sync.push_color(ros_io.stamp_to_s(msg.header.stamp), msg))

    def _on_depth(self, msg: Image) -> None:
        if self.active:
            self._paired(self._sync.push_depth(ros_io.stamp_to_s(msg.header.stamp), msg))

    def _paired(self, pair: Optional[Pair]) -> None:
        now = self._now()
        unpaired, self._sync.dropped = self._sync.dropped, 0
        if unpaired:
            self._log(self.stats.dropped(now, Drop(
                DropReason.UNPAIRED, f"colour or depth image without a partner within {self._sync.slop_s:g} s",
                float("nan")), unpaired))
        if pair is None:
            return
        self.stats.pair_received(now)
        # the intrinsics known on arrival go with the frame: a CameraInfo that comes while it waits for the
        # worker must not decide whether it had one
        old = self._slot.put((pair, now, self._intrinsics, self._info_problem))
        if old is not None:
            self._log(self.stats.dropped(now, Drop(
                DropReason.SUPERSEDED, "a newer frame arrived before this one was processed", old[0].stamp_s)))

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            fx, fy, cx, cy, w, h = ros_io.camera_info_to_k(msg)
            self._intrinsics = Intrinsics(fx, fy, cx, cy, w, h)
            self._info_frame_id = msg.header.frame_id
        except (ros_io.MessageError, ValueError) as err:   # fail closed: no trusted intrinsics, no frames
            self._intrinsics = None
            self._info_problem = f"camera info rejected: {err}"

    def _on_odom(self, msg: Odometry) -> None:
        now = self._now()
        try:
            t, x, y, yaw, v, w = ros_io.odometry_to_tuple(msg)
            status = self.processor.on_odom(OdomSample(t, x, y, yaw, v, w))
        except ValueError as err:   # MessageError is one
            self._log(self.stats.note(now, "bad_odometry", f"odometry rejected: {err}"))
            return
        self._log(self.frame_ids.check("odometry", msg.child_frame_id, self._base_frame_id, "ros.base_frame_id"))
        self.stats.odom_received(now)
        if status.reset_needed:
            self.stats.odom_reset()
            self._log(self.stats.note(now, "odometry_reset", f"odometry {status.value} at {t:.3f} s: "
                                                             "odometry history restarted, tracks reset"))
        with self._odom_cond:
            self._odom_cond.notify_all()

    # --- worker thread: process ----------------------------------------------------------------------

    def _work(self) -> None:
        while not self._stopping.is_set():
            item = self._slot.take(timeout_s=0.2)
            if item is None or self._stopping.is_set():
                continue
            pair, received_s, intrinsics, info_problem = item
            try:
                self._handle(pair, received_s, intrinsics, info_problem)
            except Exception as err:  # a bug must not stop perception: report it and take the next frame
                if self._stopping.is_set() or not rclpy.ok(context=self.context):
                    return
                self._log(self.stats.dropped(self._now(), Drop(
                    DropReason.INTERNAL_ERROR, f"{type(err).__name__}: {err}", pair.stamp_s)))
                self.get_logger().debug(traceback.format_exc())

    def _handle(self, pair: Pair, received_s: float, intrinsics: Optional[Intrinsics], info_problem: str) -> None:
        stamp = pair.stamp_s
        ahead_s = stamp - self._now()
        if ahead_s > self._max_future_s:   # a camera clock ahead: no evidence of a fresh scene
            return self._drop(Drop(DropReason.STAMPED_AHEAD, f"colour image stamped {ahead_s:.1f} s ahead of "
                                   f"this clock (more than {self._max_future_s:g} s)", stamp))
        self._check_frames(pair)
        t0 = time.perf_counter()
        try:
            rgb = ros_io.color_to_numpy(pair.color)
        except ros_io.MessageError as err:
            return self._drop(Drop(DropReason.BAD_COLOUR, str(err), stamp))
        try:
            depth = ros_io.depth_to_numpy(pair.depth)
        except ros_io.MessageError as err:
            return self._drop(Drop(DropReason.BAD_DEPTH, str(err), stamp))
        if intrinsics is None:
            return self._drop(Drop(DropReason.NO_CAMERA_INFO, info_problem, stamp))
        convert_ms = (time.perf_counter() - t0) * 1e3
        self._wait_for_odometry(stamp)
        frame = self.processor.process(rgb, depth, intrinsics, stamp)
        if frame is None:
            return self._drop(self.processor.last_drop)
        t1 = time.perf_counter()
        self._tracks_pub.publish(String(data=json.dumps(codec.encode_frame(frame, self._frame_id))))
        t2 = time.perf_counter()
        if frame.detected:  # a coasted frame measured nothing: no tokens message rather than an empty one
            self._tokens_pub.publish(String(data=json.dumps(codec.encode_tokens(frame, self._frame_id))))
        self._markers_pub.publish(build_markers(frame.tracks, frame.forecasts, frame.stamp_s, self._frame_id))
        now = self._now()
        self.stats.frame_processed(now, frame, (now - received_s) * 1e3, {
            "convert": convert_ms, "publish_tracks": (t2 - t1) * 1e3,
            "publish_tokens_markers": (time.perf_counter() - t2) * 1e3})

    def _check_frames(self, pair: Pair) -> None:
        """Depth aligned to colour and camera info of the colour camera, by their frame ids (a warning)."""
        colour = pair.color.header.frame_id
        self._log(self.frame_ids.check("depth image", pair.depth.header.frame_id, colour, "the colour image's"))
        if self._info_frame_id is not None:
            self._log(self.frame_ids.check("camera info", self._info_frame_id, colour, "the colour image's"))

    def _wait_for_odometry(self, stamp_s: float) -> None:
        """Images usually beat odometry by a few ms: give it ``odom_wait_s`` to cover the stamp."""
        deadline = self._now() + self._odom_wait_s
        with self._odom_cond:
            while not self._stopping.is_set():
                drop = self.processor.check_stamp(stamp_s)
                left = deadline - self._now()
                if drop is None or drop.reason not in _WAIT_FOR or left <= 0:
                    return
                self._odom_cond.wait(left)

    def _drop(self, drop: Drop) -> None:
        self._log(self.stats.dropped(self._now(), drop))

    def _log(self, line: Optional[str]) -> None:
        if line:
            self.get_logger().warning(line)

    # --- diagnostics ----------------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        report = self.stats.report(self._now())
        values = [*report.values, ("frame_id_warning", self.frame_ids.last_warning), *self._extra_values()]
        status = DiagnosticStatus(level=bytes([report.level]), name=self.get_fully_qualified_name(),
                                  message=report.message, hardware_id=self.cfg.ros.color_topic,
                                  values=[KeyValue(key=k, value=v) for k, v in values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def _extra_values(self) -> list[tuple[str, str]]:
        return []

    def close(self) -> None:
        """Stop the worker (it finishes the frame in hand); call before destroying the node."""
        self._stopping.set()
        self._slot.close()
        with self._odom_cond:
            self._odom_cond.notify_all()
        self._worker.join(timeout=10.0)


class ManagedPerceptionNode(LifecycleNodeMixin, PerceptionNode):
    """Perception as a managed node (``deepspatial run --managed``), brought up with the supervisor by
    ``nav2_lifecycle_manager``: only while active does it subscribe to the images and run the detector, so an
    inactive node receives no image and publishes no tracks. Odometry keeps feeding the history in every state
    (activation does not wait for it to fill)."""

    STARTS_ACTIVE = False

    def __init__(self, cfg: Config, processor: FrameProcessor, *, on_finalized: Callable[[], None] = lambda: None,
                 **kwargs) -> None:
        PerceptionNode.__init__(self, cfg, processor, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self._on_finalized = on_finalized

    def _off(self, reason: str) -> TransitionCallbackReturn:
        self.active = False
        self.subscribe_images(False)
        self._slot.take(timeout_s=0.0)   # a pair waiting for the worker is not processed after this
        self.get_logger().info(f"lifecycle: {reason}; not detecting")
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._off("configured (inactive)")

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        self.subscribe_images(True)
        self.get_logger().info("lifecycle: activated; detecting")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._off("deactivated")

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._off("cleaned up (unconfigured)")

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._off(f"shut down from {state.label}")
        self._on_finalized()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._off(f"error in a transition from {state.label}")

    def _extra_values(self) -> list[tuple[str, str]]:
        return [("lifecycle", self._state_machine.current_state[1])]

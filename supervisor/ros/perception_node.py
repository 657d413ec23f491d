"""The perception ROS 2 node (SPEC 5): RGB-D + odometry in; tokens, tracks, markers and diagnostics out.

A thin adapter (STYLE #2): messages are decoded by ``supervisor.ros.ros_io``, paired by ``FrameSync``, run
through ``perception.frame_processor.FrameProcessor`` and the results encoded by ``perception.codec``;
every decision lives in those pure modules. Colour, depth and camera info use sensor-data QoS; a
colour/depth pair matches when the stamps agree within ``camera.sync_slop_s``.

Several cameras (``cameras:``, ``Config.camera_sources()``): each is subscribed on its own topics with
its own pairing and camera info; their frames go through the one processor (one tracker, one odometry
history) and every tracks message says which camera took it and the ground it saw (``view``). With one
camera (no ``cameras:``) the topics are ``ros.*_topic`` as before.

Nodes and threads: the images, camera info and odometry are received by a node of their own,
``deepspatial_perception_input`` (``supervisor.ros.input_node.InputNode``: no services, no timers, no
/rosout), without an rclpy executor, whose Python bookkeeping at each wake-up would be most of the cost of
the ~150 messages a second per camera. Its wait loop, on a thread of its own, receives only odometry (read
in place, fed to the history), so odometry keeps flowing while a frame is processed. One worker thread
receives the images and camera info itself (``input_node.Receiver``) and runs detector -> lexical ->
tracker -> prediction on one camera's pair at a time; the node's own executor serves its services and
publishes diagnostics. The worker takes images only when it is free for the next frame: while it processes,
they wait in their DDS readers (depth 1: the newest replaces the one before it), so a frame the worker would
never get to is never copied out, and no frame is handed from thread to thread. When it is done it serves
the camera it served longest ago: the newest pair that camera's readers hold is taken (a camera with no
whole pair then: the worker waits on every camera's images and takes the first pair to complete, or the
oldest-stamped waiting). Frames replaced in a reader are not seen by the node and not counted (the frames a
camera sent, less the pairs received, is that figure); a pair replaced in the node before the worker took it
is dropped as ``superseded`` and counted. An image stamped after the newest odometry waits up to
``ros.odom_wait_s`` for odometry to catch up. Any frame that cannot be used (colour other than
rgb8/bgr8/rgba8/bgra8/mono8, depth other than 16UC1/mono16 (counts of ``camera.depth_unit_m``) and 32FC1
(metres), truncated data, colour/depth/camera-info size mismatch, no camera info, a stamp outside the
odometry history or more than ``ros.max_future_stamp_s`` ahead of the node clock, a failing model) is
dropped, counted under its reason in ``/diagnostics`` (and, with several cameras, under
``camera.NAME.frames_dropped``) and logged at most once per reason every 5 s — never a crash, never a
silent stall.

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
     "view": {"camera", "stamp_s", "x", "y", "yaw", "half_fov_rad", "range_m"},   # the camera, its sector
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
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from perception import codec
from perception.frame_processor import Drop, DropReason, FrameProcessor
from perception.types import Intrinsics, OdomSample
from supervisor.ros import ros_clock, ros_io
from supervisor.ros.frame_ids import FrameIdCheck
from supervisor.config import CameraSource, Config
from supervisor.ros.frame_sync import FrameSync, Pair
from supervisor.ros.input_node import InputNode, Receiver
from supervisor.ros.latest import OldestOfLatest
from supervisor.ros.markers import build_markers
from supervisor.ros.perception_stats import PerceptionStats
from supervisor.process_tuning import name_os_thread

NODE_NAME = "deepspatial_perception"
INPUT_NODE_NAME = NODE_NAME + "_input"
# Odometry comes at 50-200 Hz: a deeper best-effort queue than the sensor profile's 5 so a busy moment
# does not lose samples (best effort matches both reliable and best-effort publishers).
ODOM_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
#: Sensor-data QoS with one image kept: while the worker is busy the images are held in the reader, and the
#: newest replaces the one before it there, not copied out to be dropped as superseded.
IMAGE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
_CAMERA_INFO_BODY = 12   # a serialized CameraInfo: 4 bytes of CDR header, then the stamp's 8
_WAIT_FOR = (DropReason.NO_ODOMETRY, DropReason.AFTER_ODOMETRY)   # odometry may still come for these


class _CameraInput:
    """One camera's receiving side: its topics (``CameraSource``), colour/depth pairing, and the intrinsics
    of its latest valid CameraInfo (or why there are none)."""

    def __init__(self, source: CameraSource) -> None:
        self.source = source
        self.name = source.name
        self.sync = FrameSync(source.sync_slop_s)
        self.intrinsics: Optional[Intrinsics] = None
        self.info_problem = f"no CameraInfo received on {source.camera_info_topic}"
        self.info_frame_id: Optional[str] = None
        self.info_body: Optional[bytes] = None   # the last CameraInfo's bytes after its stamp
        self.info_sub = None
        self.image_subs: list = []
        # the worker left the images in their readers since this camera's last pair: the first image left
        # without a partner then is one whose partner was replaced there (superseded), not a missing stream
        self.held_since_pair = False

    def inputs(self) -> list:
        """What the worker receives of this camera: its camera info first (a frame carries the intrinsics
        known when it arrived), then its images."""
        return [self.info_sub, *self.image_subs]

    def waited_on(self) -> list:
        """What a worker waiting for this camera wakes for: its images, and its camera info only while it
        has no usable one. A camera sends the same calibration with every frame: once one is known, a new
        one is taken with the next images (it applies from that frame; within 0.2 s without images), not woken
        for at 30 Hz."""
        return self.image_subs if self.intrinsics is not None else self.inputs()


class PerceptionNode(Node):
    """Subscriptions, publishers and the worker thread around one ``FrameProcessor``, for every camera of
    ``cfg.camera_sources()``: each camera its own pairing, camera info and pending pair; ONE worker serves the
    cameras in turn, each time the newest pair of the camera it served longest ago (the processor applies a
    frame a little older than another camera's last one just after it, ``FrameProcessor.REORDER_S``).

    Cheap per frame: every input is received serialized (``raw=True``): images and odometry are read in
    place (``ros_io.image_from_cdr``, ``ros_io.odometry_from_cdr``: no Python message, no copy of the
    pixels), camera info is decoded only when it changes; tokens and markers are built and published only
    while someone subscribes to them."""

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
        self.active = self.STARTS_ACTIVE   # off: images are not paired, so nothing is detected
        self.cameras = {src.name: _CameraInput(src) for src in cfg.camera_sources()}
        self.stats = PerceptionStats(odom_timeout_s=cfg.supervisor.odom_timeout_s, cameras=tuple(self.cameras))
        # per camera: (camera, pair, received at, its intrinsics when it arrived, or why there were none)
        self._slot: OldestOfLatest[tuple[_CameraInput, Pair, float, Optional[Intrinsics], str]] = OldestOfLatest()
        self._odom_cond = threading.Condition()
        r = cfg.ros
        self._turns = list(self.cameras)   # the worker's order of service: the camera served longest ago first
        self.input = InputNode(self, INPUT_NODE_NAME, "ds-perc-input")
        self._receiver = Receiver(self.input)   # the worker's: images and camera info
        if self.active:
            self.subscribe_images(True)
        for cam in self.cameras.values():
            cam.info_sub = self.input.subscribe(
                CameraInfo, cam.source.camera_info_topic, lambda raw, cam=cam: self._on_info(cam, raw),
                ros_io.SENSOR_QOS, raw=True, loop=False)
        self.input.subscribe(Odometry, r.odom_topic, self._on_odom, ODOM_QOS, raw=True)
        self._tokens_pub = self.create_publisher(String, r.tokens_topic, ros_io.DATA_QOS)
        self._tracks_pub = self.create_publisher(String, r.tracks_topic, ros_io.DATA_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, r.markers_topic, ros_io.DATA_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", ros_io.DATA_QOS)
        self.create_timer(r.diagnostics_period_s, self._publish_diagnostics)
        self._stopping = threading.Event()
        self._worker = threading.Thread(target=self._work, name="perception-worker", daemon=True)
        self._worker.start()

    # --- receiving: images and camera info on the worker, odometry on the input thread ----------------

    def subscribe_images(self, on: bool) -> None:
        """Colour and depth subscriptions of every camera on or off (a managed node off while inactive: no
        image is even received, so an inactive node costs next to nothing)."""
        for cam in self.cameras.values():
            if on and not cam.image_subs:
                src = cam.source
                cam.image_subs = [
                    self.input.subscribe(Image, src.color_topic, lambda raw, cam=cam: self._on_image(cam, raw, True),
                                         IMAGE_QOS, raw=True, loop=False),
                    self.input.subscribe(Image, src.depth_topic, lambda raw, cam=cam: self._on_image(cam, raw, False),
                                         IMAGE_QOS, raw=True, loop=False)]
            elif not on:
                subs, cam.image_subs = cam.image_subs, []
                self._receiver.wake()   # a worker waiting on them lets go at once
                for sub in subs:
                    self.input.unsubscribe(sub)

    def _on_image(self, cam: _CameraInput, raw: bytes, colour: bool) -> None:
        """A serialized colour or depth image: its header read in place and pushed into the camera's pairing."""
        if not self.active:
            return
        try:
            image = ros_io.image_from_cdr(raw)
        except ros_io.MessageError as err:
            reason = DropReason.BAD_COLOUR if colour else DropReason.BAD_DEPTH
            return self._drop(Drop(reason, str(err), float("nan")), cam.name)
        push = cam.sync.push_color if colour else cam.sync.push_depth
        self._paired(cam, push(image.stamp_s, image))

    def _paired(self, cam: _CameraInput, pair: Optional[Pair]) -> None:
        now = self._now()
        unpaired, cam.sync.dropped = cam.sync.dropped, 0
        if unpaired and cam.held_since_pair:   # its partner was replaced in the reader while the worker was busy
            cam.held_since_pair = False         # once: a camera whose depth stops still shows as unpaired
            self._log(self.stats.dropped(now, Drop(
                DropReason.SUPERSEDED, "an image whose partner was replaced by a newer one while the worker was "
                "busy", float("nan")), unpaired, camera=cam.name))
        elif unpaired:
            self._log(self.stats.dropped(now, Drop(
                DropReason.UNPAIRED, f"colour or depth image without a partner within {cam.sync.slop_s:g} s",
                float("nan")), unpaired, camera=cam.name))
        if pair is None:
            return
        cam.held_since_pair = False
        self.stats.pair_received(now, cam.name)
        # the intrinsics known on arrival go with the frame: a CameraInfo that comes while it waits for the
        # worker must not decide whether it had one
        old = self._slot.put(cam.name, pair.stamp_s, (cam, pair, now, cam.intrinsics, cam.info_problem))
        if old is not None:
            self._log(self.stats.dropped(now, Drop(
                DropReason.SUPERSEDED, "a newer frame arrived before this one was processed", old[1].stamp_s),
                camera=cam.name))

    def _on_info(self, cam: _CameraInput, raw: bytes) -> None:
        """A serialized CameraInfo. A camera sends the same calibration with every frame and only the stamp
        changes, so it is decoded only when what follows the stamp changes."""
        body = raw[_CAMERA_INFO_BODY:]
        if body == cam.info_body:
            return
        cam.info_body = body
        try:
            msg = deserialize_message(raw, CameraInfo)
            fx, fy, cx, cy, w, h = ros_io.camera_info_to_k(msg)
            cam.intrinsics = Intrinsics(fx, fy, cx, cy, w, h)
            cam.info_frame_id = msg.header.frame_id
        except Exception as err:   # fail closed: no trusted intrinsics, no frames
            cam.intrinsics = None
            cam.info_problem = f"camera info rejected: {err}"

    def _on_odom(self, raw: bytes) -> None:
        now = self._now()
        try:
            (t, x, y, yaw, v, w), child_frame_id = ros_io.odometry_from_cdr(raw)
            status = self.processor.on_odom(OdomSample(t, x, y, yaw, v, w))
        except ValueError as err:   # MessageError is one
            self._log(self.stats.note(now, "bad_odometry", f"odometry rejected: {err}"))
            return
        self._log(self.frame_ids.check("odometry", child_frame_id, self._base_frame_id, "ros.base_frame_id"))
        self.stats.odom_received(now)
        if status.reset_needed:
            self.stats.odom_reset()
            self._log(self.stats.note(now, "odometry_reset", f"odometry {status.value} at {t:.3f} s: "
                                                             "odometry history restarted, tracks reset"))
        with self._odom_cond:
            self._odom_cond.notify_all()

    # --- worker thread: process ----------------------------------------------------------------------

    def _work(self) -> None:
        name_os_thread("ds-perc-worker")
        while not self._stopping.is_set():
            item = self._next_pair()
            if item is None or self._stopping.is_set():
                continue
            cam, pair, received_s, intrinsics, info_problem = item
            for each in self.cameras.values():   # their images wait in the readers while this one is processed
                each.held_since_pair = True
            self._turns.remove(cam.name)   # served: last in turn
            self._turns.append(cam.name)
            try:
                self._handle(cam, pair, received_s, intrinsics, info_problem)
            except Exception as err:  # a bug must not stop perception: report it and take the next frame
                if self._stopping.is_set() or not rclpy.ok(context=self.context):
                    return
                self._drop(Drop(DropReason.INTERNAL_ERROR, f"{type(err).__name__}: {err}", pair.stamp_s), cam.name)
                self.get_logger().debug(traceback.format_exc())

    def _next_pair(self):
        """The camera served longest ago first: only its readers are read (the newest images they hold), so
        the others' stay there uncopied. If it has no whole pair now, the worker waits on every camera and
        takes the first pair to complete, or the oldest waiting; None after 0.2 s without one."""
        turn = self.cameras[self._turns[0]]
        self._receiver.receive(turn.inputs(), 0.0)
        item = self._slot.take(timeout_s=0.0, key=turn.name)
        deadline = time.monotonic() + 0.2
        while item is None and not self._stopping.is_set() and (left := deadline - time.monotonic()) > 0:
            cameras = self.cameras.values()
            self._receiver.receive([sub for cam in cameras for sub in cam.inputs()], left,
                                   wait_on={sub for cam in cameras for sub in cam.waited_on()})
            item = self._slot.take(timeout_s=0.0)
        return item

    def _handle(self, cam: _CameraInput, pair: Pair, received_s: float, intrinsics: Optional[Intrinsics],
                info_problem: str) -> None:
        stamp = pair.stamp_s
        ahead_s = stamp - self._now()
        if ahead_s > self._max_future_s:   # a camera clock ahead: no evidence of a fresh scene
            return self._drop(Drop(DropReason.STAMPED_AHEAD, f"colour image stamped {ahead_s:.1f} s ahead of "
                                   f"this clock (more than {self._max_future_s:g} s)", stamp), cam.name)
        self._check_frames(cam, pair)
        t0 = time.perf_counter()
        try:
            rgb = ros_io.color_to_numpy(pair.color)
        except ros_io.MessageError as err:
            return self._drop(Drop(DropReason.BAD_COLOUR, str(err), stamp), cam.name)
        try:
            depth = ros_io.depth_to_numpy(pair.depth)
        except ros_io.MessageError as err:
            return self._drop(Drop(DropReason.BAD_DEPTH, str(err), stamp), cam.name)
        if intrinsics is None:
            return self._drop(Drop(DropReason.NO_CAMERA_INFO, info_problem, stamp), cam.name)
        convert_ms = (time.perf_counter() - t0) * 1e3
        self._wait_for_odometry(stamp)
        frame = self.processor.process(rgb, depth, intrinsics, stamp, camera=cam.name)
        if frame is None:
            return self._drop(self.processor.last_drop, cam.name)
        t1 = time.perf_counter()
        self._tracks_pub.publish(ros_io.string_message(json.dumps(codec.encode_frame(frame, self._frame_id))))
        t2 = time.perf_counter()
        # a coasted frame measured nothing: no tokens message rather than an empty one; tokens and markers
        # only for someone listening (building them costs as much as the tracks message)
        if frame.detected and self._tokens_pub.get_subscription_count():
            self._tokens_pub.publish(ros_io.string_message(json.dumps(codec.encode_tokens(frame, self._frame_id))))
        if self._markers_pub.get_subscription_count():
            self._markers_pub.publish(build_markers(frame.tracks, frame.forecasts, frame.stamp_s, self._frame_id))
        now = self._now()
        self.stats.frame_processed(now, frame, (now - received_s) * 1e3, {
            "convert": convert_ms, "publish_tracks": (t2 - t1) * 1e3,
            "publish_tokens_markers": (time.perf_counter() - t2) * 1e3}, camera=cam.name)

    def _check_frames(self, cam: _CameraInput, pair: Pair) -> None:
        """Depth aligned to colour and camera info of the colour camera, by their frame ids (a warning)."""
        colour = pair.color.frame_id
        self._log(self.frame_ids.check("depth image", pair.depth.frame_id, colour, "the colour image's"))
        if cam.info_frame_id is not None:
            self._log(self.frame_ids.check("camera info", cam.info_frame_id, colour, "the colour image's"))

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

    def _drop(self, drop: Drop, camera: str = "") -> None:
        self._log(self.stats.dropped(self._now(), drop, camera=camera))

    def _log(self, line: Optional[str]) -> None:
        if line:
            self.get_logger().warning(line)

    # --- diagnostics ----------------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        report = self.stats.report(self._now(), expecting_frames=self.active)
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
        """Stop receiving and the worker (it finishes the frame in hand); call before destroying the node."""
        self._stopping.set()
        self._receiver.wake()
        self._slot.close()
        with self._odom_cond:
            self._odom_cond.notify_all()
        self._worker.join(timeout=10.0)
        self._receiver.close()
        self.input.close()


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
        self._slot.clear()   # a pair waiting for the worker is not processed after this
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

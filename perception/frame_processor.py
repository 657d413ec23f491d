"""One synchronised RGB-D frame through the whole front end: detector -> lexical -> tracker -> prediction.

The perception node is a thin adapter around this (STYLE #2): it decodes messages into arrays and hands
them here, so everything that decides (which frames to drop and why, when to forget the tracks) is plain
Python that tests drive without a ROS graph. A frame this cannot use is *dropped with a reason*
(``last_drop``), never half-processed and never waited on forever: an image stamped outside the
odometry history cannot be put in the odom frame, so it is dropped, and the node says so in its
diagnostics.

Several cameras (``cameras``): each has its own mount, depth unit, range and detection cap, its frames are
put in odom through the one odometry history at their own stamps, and their tokens join the one tracker
(a person seen by two cameras is one track). A camera's frame counts misses only for the tracks inside
the ground sector it saw (``CameraView``; the tracker's ``visible``): a track behind the front camera is
the rear camera's to measure. Frames of two cameras come interleaved and a little out of stamp order, so:
a frame must be newer than its own camera's previous one (else ``out_of_order``); one up to
``REORDER_S`` older than the tracker's last update, or as old (another camera's, or synchronised cameras'
equal stamps), is applied just after that last stamp (``TICK_S``, 1 us: the frames' stamps stay strictly
increasing, as the supervisor wants; its tokens are placed with the pose at their own stamp, and
``view.stamp_s`` is its own), one older still is dropped as ``out_of_order``. With one camera this is the old rule: a frame not after the previous is dropped.

Odometry arrives on another thread (``on_odom``); a teleport, a clock going backwards or a long silence
restarts the egomotion history and schedules a tracker reset, applied at the start of the next frame so
the odometry callback never waits for a frame being processed.
"""
from __future__ import annotations

import enum
import math
import threading
import time
from dataclasses import dataclass, replace
from typing import Callable, Optional, Protocol, Sequence

import numpy as np

from perception.egomotion import CameraExtrinsic, Egomotion, OdomStatus, base_to_odom, wrap_angle
from perception.lexical import LexicalParams, tokens_for_frame
from perception.pipeline import Pipeline
from perception.types import CameraView, Detection, Frame, Intrinsics, OdomSample, RobotState


class FrameDetector(Protocol):
    """What the processor needs of a detector: RGB HxWx3 uint8 in, detections in its pixels out.

    ``perception.detector.Detector`` is one (RGB is its default order); tests may pass a tiny fake.
    """

    def detect(self, image: np.ndarray) -> list[Detection]:
        """Detections in ``image``; may raise on a broken model (the frame is then dropped)."""


class DropReason(str, enum.Enum):
    """Why a frame produced no tracks. The values name the reason in diagnostics and logs."""

    # found by the node while decoding messages
    BAD_COLOUR = "bad_colour_image"          # unsupported encoding, truncated data, bad step
    BAD_DEPTH = "bad_depth_image"
    NO_CAMERA_INFO = "no_camera_info"        # no (valid) CameraInfo received yet
    UNPAIRED = "unpaired"                    # colour or depth without a partner within the slop
    SUPERSEDED = "superseded"                # a newer pair arrived while this one waited (newest wins)
    # found here
    SIZE_MISMATCH = "size_mismatch"          # colour vs depth vs CameraInfo sizes
    BAD_STAMP = "bad_stamp"                  # not finite
    STAMPED_AHEAD = "stamped_ahead"          # ahead of the node clock by more than ros.max_future_stamp_s
    OUT_OF_ORDER = "out_of_order"            # not after the previous processed frame
    NO_ODOMETRY = "no_odometry"              # no odometry received yet
    BEFORE_ODOMETRY = "before_odometry"      # older than the oldest odometry held
    AFTER_ODOMETRY = "after_odometry"        # newer than the newest odometry (it never caught up)
    DETECTOR_FAILED = "detector_failed"
    LEXICAL_FAILED = "lexical_failed"
    INTERNAL_ERROR = "internal_error"        # a bug: reported, the node goes on with the next frame


@dataclass(frozen=True)
class Drop:
    """A dropped frame: the reason, a human sentence with the numbers, and the frame's stamp."""

    reason: DropReason
    detail: str
    stamp_s: float

    def __str__(self) -> str:
        return f"{self.reason.value}: {self.detail}"


def check_images(rgb: np.ndarray, depth: np.ndarray, intrinsics: Intrinsics) -> Optional[str]:
    """None when the colour, depth and intrinsics belong together, else why not (a size mismatch)."""
    if not (isinstance(rgb, np.ndarray) and rgb.ndim == 3 and rgb.shape[2] == 3 and rgb.dtype == np.uint8):
        return f"colour must be HxWx3 uint8, got {getattr(rgb, 'dtype', type(rgb))} {getattr(rgb, 'shape', '')}"
    if not (isinstance(depth, np.ndarray) and depth.ndim == 2
            and (depth.dtype == np.uint16 or np.issubdtype(depth.dtype, np.floating))):
        return f"depth must be HxW uint16 or float, got {getattr(depth, 'dtype', type(depth))} " \
               f"{getattr(depth, 'shape', '')}"
    if rgb.shape[:2] != depth.shape:
        return f"colour is {rgb.shape[1]}x{rgb.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}"
    h, w = depth.shape
    if (intrinsics.width and intrinsics.width != w) or (intrinsics.height and intrinsics.height != h):
        return f"camera info is for {intrinsics.width}x{intrinsics.height} but the images are {w}x{h}"
    return None


@dataclass(frozen=True)
class Camera:
    """One camera of a processor: its name, mounting in base_link, lexical parameters (its depth unit and
    range) and how far its view reaches (``CameraView.range_m``: the far end of its depth range)."""

    name: str
    extrinsic: CameraExtrinsic
    lexical: LexicalParams

    def view(self, pose: RobotState, intrinsics: Intrinsics, stamp_s: float) -> CameraView:
        """The ground sector this camera saw at ``stamp_s`` from the base ``pose``: apex at the camera, its
        heading, half the horizontal field of view atan(w / 2 fx) and the far depth limit."""
        t = self.extrinsic.translation_m
        x, y, _ = base_to_odom(np.array([float(t[0]), float(t[1]), float(t[2])]), pose)
        width = intrinsics.width or 2.0 * intrinsics.cx
        return CameraView(camera=self.name, stamp_s=stamp_s, x=float(x), y=float(y),
                          yaw=wrap_angle(pose.yaw + float(self.extrinsic.rpy_rad[2])),
                          half_fov_rad=math.atan(width / (2.0 * intrinsics.fx)), range_m=self.lexical.max_range_m)


def view_contains(view: CameraView, x: float, y: float) -> bool:
    """Is the odom point (x, y) inside the sector ``view`` saw (within range and the horizontal FOV)?"""
    dx, dy = x - view.x, y - view.y
    if dx * dx + dy * dy > view.range_m * view.range_m:
        return False
    return abs(wrap_angle(math.atan2(dy, dx) - view.yaw)) <= view.half_fov_rad


class FrameProcessor:
    """``process(rgb, depth, intrinsics, stamp_s) -> Frame | None``; ``on_odom(sample) -> OdomStatus``.

    ``Frame.timings_ms`` holds ``detector``, ``lexical``, ``tracking``, ``prediction`` and ``total``
    (frame in -> tracks and forecasts out), and the detector's own stages when it reports them
    (``Detector.last_timings_ms``: ``letterbox``, ``inference``, ``postprocess``). A frame the detector is
    not due on (``Pipeline.detect_due``, the pipeline's ``max_detect_hz``) is coasted: ``Frame.detected`` False,
    timings ``coast`` and ``prediction`` only, so ``total`` is always a detected frame's.
    ``process`` is called from one thread at a time; ``on_odom`` may be called concurrently from another.
    ``cameras``: every camera by name (module docstring); none: the one camera ``front`` with ``lexical``
    and ``egomotion.extrinsic``. Every frame carries its camera's ``view``.
    """

    #: a frame this much older than the tracker's last update (another camera's) is applied at that stamp
    REORDER_S = 0.05
    #: ... plus this, so every published frame is newer than the last (the supervisor drops a repeated stamp)
    TICK_S = 1e-6

    def __init__(self, detector: FrameDetector, egomotion: Egomotion, pipeline: Pipeline,
                 lexical: LexicalParams = LexicalParams(),
                 clock: Callable[[], float] = time.perf_counter, cameras: Sequence[Camera] = ()) -> None:
        cameras = tuple(cameras) or (Camera("front", egomotion.extrinsic, lexical),)
        if any(c.lexical.bgr for c in cameras) or lexical.bgr:
            raise ValueError("FrameProcessor takes RGB images; convert BGR before (LexicalParams.bgr=False)")
        if len({c.name for c in cameras}) != len(cameras):
            raise ValueError(f"camera names must differ, got {[c.name for c in cameras]}")
        self.detector = detector
        self.egomotion = egomotion
        self.pipeline = pipeline
        self.lexical = lexical
        self.cameras: dict[str, Camera] = {c.name: c for c in cameras}
        self._first_camera = cameras[0].name
        self._several = len(cameras) > 1
        self._clock = clock
        self._lock = threading.Lock()
        self._reset_pending = False
        self._last_stamp_s: Optional[float] = None            # the tracker's last update
        self._camera_last_s: dict[str, float] = {}            # each camera's last frame
        self.last_drop: Optional[Drop] = None
        self.resets = 0

    # --- odometry (any thread) ----------------------------------------------------------------------

    def on_odom(self, sample: OdomSample) -> OdomStatus:
        """Feed one odometry sample; schedules a tracker reset when the history had to restart.

        Raises ValueError on a non-finite field (the caller reports it; nothing is stored).
        """
        status = self.egomotion.add(sample)
        if status.reset_needed:
            with self._lock:
                self._reset_pending = True
                self.resets += 1
        return status

    # --- frames (one thread) ------------------------------------------------------------------------

    def check_stamp(self, stamp_s: float) -> Optional[Drop]:
        """None when odometry covers ``stamp_s`` (a pose can be interpolated there), else the Drop."""
        if not math.isfinite(stamp_s):
            return Drop(DropReason.BAD_STAMP, f"stamp {stamp_s!r} is not finite", stamp_s)
        span = self.egomotion.span_s
        if span is None:
            return Drop(DropReason.NO_ODOMETRY, "no odometry received yet", stamp_s)
        oldest, newest = span
        if stamp_s < oldest:
            return Drop(DropReason.BEFORE_ODOMETRY,
                        f"image at {stamp_s:.3f} s is {oldest - stamp_s:.3f} s older than the odometry history "
                        f"[{oldest:.3f}, {newest:.3f}] s", stamp_s)
        if stamp_s > newest + self.egomotion.newest_tolerance_s:
            return Drop(DropReason.AFTER_ODOMETRY,
                        f"image at {stamp_s:.3f} s is {stamp_s - newest:.3f} s newer than the newest odometry "
                        f"({newest:.3f} s)", stamp_s)
        return None

    def process(self, rgb: np.ndarray, depth: np.ndarray, intrinsics: Intrinsics, stamp_s: float,
                camera: Optional[str] = None) -> Optional[Frame]:
        """The frame's tokens, tracks and forecasts, or None with ``last_drop`` saying why.

        ``rgb`` is HxWx3 uint8 RGB; ``depth`` the aligned HxW depth (uint16 counts of the camera's
        ``depth_unit_m``, or float metres); ``stamp_s`` the colour image's stamp; ``camera`` its name
        (default: the first camera).
        """
        t0 = self._clock()
        self.last_drop = None
        cam = self.cameras.get(self._first_camera if camera is None else camera)
        if cam is None:
            raise ValueError(f"unknown camera {camera!r} (cameras: {', '.join(self.cameras)})")
        problem = check_images(rgb, depth, intrinsics)
        if problem:
            return self._drop(DropReason.SIZE_MISMATCH, problem, stamp_s)
        self._apply_pending_reset()
        drop = self.check_stamp(stamp_s)
        pose = None if drop else self.egomotion.pose_at(stamp_s)
        if pose is None:  # (or the history restarted between the check and the read: check again)
            self.last_drop = drop or self.check_stamp(stamp_s) or \
                Drop(DropReason.BEFORE_ODOMETRY, "the odometry history restarted", stamp_s)
            return None
        at_s = self._applied_stamp(cam.name, stamp_s)
        if at_s is None:
            return None
        # the robot where the tracks are (the tracker's stamp); the tokens and the view where the camera was
        robot = pose if at_s == stamp_s else (self.egomotion.pose_at(at_s) or replace(pose, stamp_s=at_s))
        view = cam.view(pose, intrinsics, stamp_s)
        if not self.pipeline.detect_due(stamp_s, cam.name):
            frame = self.pipeline.coast(at_s, robot)
            self._stepped(cam.name, stamp_s, at_s)
            return replace(frame, view=view)
        td = self._clock()
        try:
            detections = self.detector.detect(rgb)
        except Exception as err:  # a broken model must not take the node down: drop and report
            return self._drop(DropReason.DETECTOR_FAILED, f"{type(err).__name__}: {err}", stamp_s)
        t1 = self._clock()
        try:
            tokens = tokens_for_frame(detections, depth, intrinsics, stamp_s, colour=rgb, params=cam.lexical,
                                      pose=pose, extrinsic=cam.extrinsic, skip_invalid=True)
        except ValueError as err:
            return self._drop(DropReason.LEXICAL_FAILED, str(err), stamp_s)
        t2 = self._clock()
        visible = (lambda x, y: view_contains(view, x, y)) if self._several else None
        frame = self.pipeline.step(tokens, at_s, robot, visible=visible, camera=cam.name,
                                   seen_s=None if at_s == stamp_s else stamp_s)
        t3 = self._clock()
        self._stepped(cam.name, stamp_s, at_s)
        timings = {**getattr(self.detector, "last_timings_ms", {}),
                   "detector": (t1 - td) * 1e3, "lexical": (t2 - t1) * 1e3,
                   "tracking": frame.timings_ms.get("tracking", 0.0),
                   "prediction": frame.timings_ms.get("prediction", 0.0), "total": (t3 - t0) * 1e3}
        return replace(frame, timings_ms=timings, view=view)

    def _applied_stamp(self, camera: str, stamp_s: float) -> Optional[float]:
        """The stamp the tracker takes this frame at (the reorder rule, module docstring), or None: dropped."""
        own = self._camera_last_s.get(camera)
        if own is not None and stamp_s <= own:
            return self._drop(DropReason.OUT_OF_ORDER, f"image at {stamp_s:.3f} s is not after the previous "
                                                       f"frame at {own:.3f} s", stamp_s)
        last = self._last_stamp_s
        if last is None or stamp_s > last:
            return stamp_s
        if last - stamp_s <= self.REORDER_S:   # just after the last: the tracks messages' stamps keep rising
            return last + self.TICK_S
        return self._drop(DropReason.OUT_OF_ORDER, f"image of {camera} at {stamp_s:.3f} s is {last - stamp_s:.3f} s "
                                                   f"older than the last frame at {last:.3f} s (more than "
                                                   f"{self.REORDER_S:g} s)", stamp_s)

    def _stepped(self, camera: str, stamp_s: float, at_s: float) -> None:
        self._camera_last_s[camera] = stamp_s
        self._last_stamp_s = at_s

    def _apply_pending_reset(self) -> None:
        with self._lock:
            pending, self._reset_pending = self._reset_pending, False
        if pending:
            self.pipeline.reset()
            self._last_stamp_s = None
            self._camera_last_s.clear()

    def _drop(self, reason: DropReason, detail: str, stamp_s: float) -> None:
        self.last_drop = Drop(reason, detail, stamp_s)
        return None

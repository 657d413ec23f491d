"""Egomotion (SPEC 3.1): where the robot was when the image was taken, and camera points in odom.

The papers subtract the sensor's scalar speeds (LVS, AVS) from object speeds; that is only right for
motion along the line of sight. We keep a short odometry pose history instead, interpolate the base pose
at the *image* stamp and move every token into the odom frame, where a static chair stays put. Never
"latest": images reach us 20-40 ms after their stamp, and at 0.5 rad/s a 30 ms error swings a point 3 m
ahead by 4.5 cm; with jittering latency the latest-pose reading of a static chair reaches ~0.3 m/s at
10 Hz differencing, the interpolated one stays under 0.03 m/s (tests/unit/perception/test_egomotion.py). LVS / AVS
are still reported.

Planar robot: the base moves in the odom x-y plane and turns about z only (roll, pitch of the base and
odom z are taken as zero); the camera may be tilted on the base through its extrinsic.
"""
from __future__ import annotations

import bisect
import enum
import functools
import math
import threading
from typing import Optional

import numpy as np

from perception.params import Params
from perception.types import OdomSample, RobotState, Vec3

# The camera optical frame (z forward, x right, y down) expressed in the camera body frame
# (x forward, y left, z up, REP 103): columns are the optical axes in body coordinates.
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0],
                           [-1.0, 0.0, 0.0],
                           [0.0, -1.0, 0.0]])


def wrap_angle(a: float) -> float:
    """Angle in [-pi, pi] (IEEE remainder: exact, no drift for large inputs)."""
    return math.remainder(a, 2.0 * math.pi)


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): the ROS / URDF fixed-axis roll-pitch-yaw convention."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), \
        math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _points(points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"points must have shape (N, 3) or (3,), got {p.shape}")
    return p


#: Seconds of odometry kept by default: the stamps an image may have and still find its pose.
ODOM_HISTORY_S = 2.0


class CameraExtrinsic(Params):
    """Pose of the camera *body* (x forward, y left, z up) in base_link (the ``camera`` section's mounting).

    The fixed optical -> body rotation is applied on top, so points are given in the optical frame
    (z forward, x right, y down), as a depth image deprojects them. ``CameraExtrinsic(t, rpy)`` works too.
    """

    translation_m: Vec3 = (0.0, 0.0, 0.5)
    rpy_rad: Vec3 = (0.0, 0.0, 0.0)

    def __init__(self, *args, **kwargs) -> None:
        if len(args) > 2:
            raise TypeError(f"CameraExtrinsic takes translation_m and rpy_rad, got {len(args)} positional values")
        super().__init__(**dict(zip(("translation_m", "rpy_rad"), args)), **kwargs)

    @property
    def rotation(self) -> np.ndarray:
        """R_base_optical (3x3): base coordinates of a direction given in the optical frame."""
        return _rotation_base_optical(tuple(float(c) for c in self.rpy_rad))

    def optical_to_base(self, points) -> np.ndarray:
        """(N, 3) optical-frame points (m) -> (N, 3) base_link points (m)."""
        # p_base = R_base_optical p_opt + t
        return _points(points) @ self.rotation.T + np.asarray(self.translation_m, dtype=float)

    def optical_to_odom(self, points, pose: RobotState) -> np.ndarray:
        """(N, 3) optical-frame points -> (N, 3) odom points, through the planar base ``pose``."""
        return base_to_odom(self.optical_to_base(points), pose)


@functools.lru_cache(maxsize=64)
def _rotation_base_optical(rpy_rad: tuple[float, float, float]) -> np.ndarray:
    r = rotation_rpy(*rpy_rad) @ R_BODY_OPTICAL
    r.flags.writeable = False  # shared by every caller with this mounting
    return r


def base_to_odom(points, pose: RobotState) -> np.ndarray:
    """(N, 3) base_link points -> odom, planar: rotate by yaw about z, shift by (x, y); z unchanged."""
    p = _points(points)
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    out = np.empty(np.broadcast_shapes(p.shape, (3,)))
    # [x', y'] = Rz(yaw) [x, y] + [px, py]
    out[..., 0] = c * p[..., 0] - s * p[..., 1] + pose.x
    out[..., 1] = s * p[..., 0] + c * p[..., 1] + pose.y
    out[..., 2] = p[..., 2]
    return out


class OdomStatus(str, enum.Enum):
    """What ``Egomotion.add`` did with a sample. ``reset_needed``: tell the tracker to forget tracks."""

    FIRST = "first"            # the history was empty; stored
    OK = "ok"                  # stored
    DUPLICATE = "duplicate"    # same stamp as the newest sample; ignored
    BACKWARDS = "backwards"    # older than the newest sample (bag loop, clock reset): history restarted
    JUMP = "jump"              # moved further than any robot can (relocalisation, odom reset): restarted
    GAP = "gap"                # silent for longer than the history (driver restart): restarted

    @property
    def reset_needed(self) -> bool:
        return self in (OdomStatus.BACKWARDS, OdomStatus.JUMP, OdomStatus.GAP)


class Egomotion:
    """A bounded odometry history: LVS / AVS, the pose at any stamp inside it, camera -> odom points.

    ``pose_at`` returns None for a stamp outside [oldest, newest + newest_tolerance_s]: the caller
    drops (or defers) that image rather than use a wrong pose. The history spans at most ``history_s``
    behind the newest sample. A step between consecutive samples longer than
    ``max_jump_m + max_speed_mps * dt`` (or turning more than ``max_jump_rad + max_yaw_rate_radps * dt``)
    is a jump; a jump, a stamp going backwards or a silence longer than ``history_s`` restarts the
    history from that sample and is reported
    through the returned ``OdomStatus`` (``.reset_needed``), so the owner resets its tracker.
    Safe to feed from an odometry callback while an image callback reads it (one internal lock).
    """

    def __init__(self, extrinsic: Optional[CameraExtrinsic] = None, history_s: float = ODOM_HISTORY_S,
                 newest_tolerance_s: float = 0.001, max_jump_m: float = 0.3, max_speed_mps: float = 3.0,
                 max_jump_rad: float = 0.5, max_yaw_rate_radps: float = 4.0) -> None:
        for name, v in (("history_s", history_s), ("newest_tolerance_s", newest_tolerance_s),
                        ("max_jump_m", max_jump_m), ("max_speed_mps", max_speed_mps),
                        ("max_jump_rad", max_jump_rad), ("max_yaw_rate_radps", max_yaw_rate_radps)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"Egomotion: {name} must be a finite number >= 0, got {v!r}")
        if history_s <= 0:
            raise ValueError("Egomotion: history_s must be > 0")
        self.extrinsic = extrinsic if extrinsic is not None else CameraExtrinsic()
        self.history_s = float(history_s)
        self.newest_tolerance_s = float(newest_tolerance_s)
        self.max_jump_m = float(max_jump_m)
        self.max_speed_mps = float(max_speed_mps)
        self.max_jump_rad = float(max_jump_rad)
        self.max_yaw_rate_radps = float(max_yaw_rate_radps)
        self._stamps: list[float] = []
        self._samples: list[OdomSample] = []
        self._lock = threading.Lock()

    # --- feeding ------------------------------------------------------------------------------------

    def add(self, sample: OdomSample) -> OdomStatus:
        """Store one odometry sample; raises ValueError on a non-finite field."""
        for name in ("stamp_s", "x", "y", "yaw", "v_mps", "w_radps"):
            if not math.isfinite(getattr(sample, name)):
                raise ValueError(f"odometry sample: {name} is not finite ({getattr(sample, name)!r})")
        with self._lock:
            return self._add(sample)

    def _add(self, sample: OdomSample) -> OdomStatus:
        if not self._samples:
            self._append(sample)
            return OdomStatus.FIRST
        last = self._samples[-1]
        dt = sample.stamp_s - last.stamp_s
        if dt == 0.0:
            return OdomStatus.DUPLICATE
        if dt < 0.0:
            self._restart(sample)
            return OdomStatus.BACKWARDS
        if dt > self.history_s:
            self._restart(sample)
            return OdomStatus.GAP
        step_m = math.hypot(sample.x - last.x, sample.y - last.y)
        turn_rad = abs(wrap_angle(sample.yaw - last.yaw))
        if step_m > self.max_jump_m + self.max_speed_mps * dt or \
                turn_rad > self.max_jump_rad + self.max_yaw_rate_radps * dt:
            self._restart(sample)
            return OdomStatus.JUMP
        self._append(sample)
        return OdomStatus.OK

    def clear(self) -> None:
        with self._lock:
            self._stamps.clear()
            self._samples.clear()

    def _restart(self, sample: OdomSample) -> None:
        self._stamps.clear()
        self._samples.clear()
        self._append(sample)

    def _append(self, sample: OdomSample) -> None:
        self._stamps.append(sample.stamp_s)
        self._samples.append(sample)
        # keep stamps >= newest - history_s
        k = bisect.bisect_left(self._stamps, sample.stamp_s - self.history_s)
        if k:
            del self._stamps[:k]
            del self._samples[:k]

    # --- reading ------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def span_s(self) -> Optional[tuple[float, float]]:
        """(oldest, newest) stamp held, or None when empty."""
        with self._lock:
            return (self._stamps[0], self._stamps[-1]) if self._stamps else None

    @property
    def latest(self) -> Optional[RobotState]:
        """The newest sample as a RobotState, or None before the first sample."""
        with self._lock:
            return _state(self._samples[-1], self._samples[-1].stamp_s) if self._samples else None

    @property
    def lvs_mps(self) -> Optional[float]:
        """Latest linear velocity of the sensor/base (the papers' LVS), None before any odometry."""
        latest = self.latest
        return None if latest is None else latest.v_mps

    @property
    def avs_radps(self) -> Optional[float]:
        """Latest angular velocity (the papers' AVS), None before any odometry."""
        latest = self.latest
        return None if latest is None else latest.w_radps

    def pose_at(self, stamp_s: float) -> Optional[RobotState]:
        """Base pose at ``stamp_s`` by linear interpolation (yaw along the shorter arc), or None.

        None when the stamp is older than the oldest sample or newer than the newest by more than
        ``newest_tolerance_s`` (inside that tolerance the newest pose is held). Speeds are interpolated
        too.
        """
        if not math.isfinite(stamp_s):
            raise ValueError(f"pose_at: stamp is not finite ({stamp_s!r})")
        with self._lock:
            return self._pose_at(stamp_s)

    def _pose_at(self, stamp_s: float) -> Optional[RobotState]:
        if not self._stamps or stamp_s < self._stamps[0]:
            return None
        if stamp_s >= self._stamps[-1]:
            if stamp_s - self._stamps[-1] > self.newest_tolerance_s:
                return None
            return _state(self._samples[-1], stamp_s)
        i = bisect.bisect_right(self._stamps, stamp_s)  # stamps[i-1] <= stamp < stamps[i]
        a, b = self._samples[i - 1], self._samples[i]
        u = (stamp_s - a.stamp_s) / (b.stamp_s - a.stamp_s)
        # p(t) = a + u (b - a); yaw along the shorter arc
        return RobotState(
            x=a.x + u * (b.x - a.x), y=a.y + u * (b.y - a.y),
            yaw=wrap_angle(a.yaw + u * wrap_angle(b.yaw - a.yaw)),
            v_mps=a.v_mps + u * (b.v_mps - a.v_mps), w_radps=a.w_radps + u * (b.w_radps - a.w_radps),
            stamp_s=stamp_s)

    def camera_to_odom(self, points, stamp_s: float) -> Optional[np.ndarray]:
        """(N, 3) optical-frame points seen at ``stamp_s`` -> (N, 3) odom points, None outside history."""
        pose = self.pose_at(stamp_s)
        if pose is None:
            return None
        return self.extrinsic.optical_to_odom(points, pose)


def _state(s: OdomSample, stamp_s: float) -> RobotState:
    return RobotState(s.x, s.y, wrap_angle(s.yaw), s.v_mps, s.w_radps, stamp_s)

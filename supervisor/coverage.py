"""Where no camera sees: a command that moves the robot into ground no camera has looked at lately is limited.

``Coverage`` remembers the ground sector each camera saw on each frame (``perception.types.CameraView``, odom
frame) for ``coverage.max_age_s``. For a command (vx, vy, w) and the robot's pose now it samples the ground the
footprint (``robot.radius_m``, or ``robot.polygon`` in base_link) sweeps over ``coverage.horizon_s`` at that
constant twist (the unicycle arc; a holonomic vy too), minus the footprint now: boundary points every
``_STEP_M``, poses every ``_STEP_M`` of the fastest point's path. Turning in place a circle sweeps nothing new; a
polygon's corners do. Each sampled point must lie in a recent view's sector (apex, heading, half-angle, reach),
or in the sector (or near zone, below) of a camera carried along the command's own motion from a pose at least
``coverage.lead_s`` before the footprint reaches that point: the cameras turn with the robot and the check runs
again on every command, so on a forward arc the ground round the bend counts once a camera will have looked at
it ``lead_s`` ahead (a perception stall faults within ``supervisor.perception_timeout_s`` anyway; ``lead_s`` >=
``horizon_s`` turns the credit off). If a point is in none, ``coverage.unseen`` says what happens: ``slow`` scales the whole command by one factor
(direction kept) so the footprint's fastest point moves at ``unseen_speed_mps``; ``stop`` zeroes it; ``allow``
passes it (the service still logs it).

The near zone: a camera sees nothing below the lower edge of its image nor nearer than its depth range, and a
front camera at the robot's centre does not see the ground right beside the footprint that a forward move
brushes. Ground within ``coverage.near_m`` of the footprint now counts as seen when it lies in front of the
newest view of some camera (the half-plane ahead of the robot's centre along that camera's heading): what stands
there in the front half was, in the usual case, seen crossing the sector on its way in. So a robot with a front
camera only may drive forward from a standstill; reversing, or a polygon's rear corners turning, may not.

Not modelled (say so in the README): occlusion (a view is its whole sector, even behind a box or a wall), the
ground's height (a sector is flat), a person who walks into the near zone from the side unseen, and the motion
of the robot between now and the command's effect (the pose now is the latest odometry).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np

from perception.types import CameraView, RobotState
from supervisor.config import CameraSource, CoverageConfig, RobotConfig
from supervisor.gate import Command, ZERO

_STEP_M = 0.1          # sampling of the footprint's boundary and of its path over the horizon
_MAX_POSES = 30        # poses sampled along the horizon at most (a fast command is sampled coarser)
_MAX_VIEWS = 512       # views held at most, all cameras together (60 Hz of frames for 8 s)
_MAX_RANGE_M = 1000.0
_CACHED_SWEEPS = 32    # the sweeps of the last distinct twists (oldest out first)
_KEEP_S = 10.0         # views older than the newest by this are dropped (coverage.max_age_s <= 10)
#: A view-less frame's sector when only one camera is known: half the D435 colour stream's 69 deg (its narrower
#: one), until the perception node sends each frame's view from camera_info.
DEFAULT_HALF_FOV_RAD = math.radians(69.0) / 2.0


@dataclass(frozen=True)
class Verdict:
    """One command's check: ``unseen`` when its sweep enters unseen ground; ``out`` is the command to send."""

    unseen: bool
    out: Command
    direction: str = ""               # where the unseen ground is, in base_link: ahead, behind, left, right
    unseen_points: int = 0
    swept_points: int = 0
    fastest_mps: float = 0.0          # the footprint's fastest point at the command asked


def valid_view(view: CameraView) -> bool:
    """A view whose numbers make a sector (finite, 0 < half-angle <= pi, 0 < reach <= 1000 m, a named camera)."""
    nums = (view.stamp_s, view.x, view.y, view.yaw, view.half_fov_rad, view.range_m)
    return (isinstance(view.camera, str) and bool(view.camera)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in nums)
            and 0.0 < view.half_fov_rad <= math.pi and 0.0 < view.range_m <= _MAX_RANGE_M)


def view_from_mount(source: CameraSource, robot: RobotState, stamp_s: float,
                    half_fov_rad: float = DEFAULT_HALF_FOV_RAD) -> CameraView:
    """The sector a camera on its mount saw from the robot's pose at a frame (frames that carry no view)."""
    tx, ty, _ = source.translation_m
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    return CameraView(source.name, float(stamp_s), robot.x + c * tx - s * ty, robot.y + s * tx + c * ty,
                      robot.yaw + source.rpy_rad[2], half_fov_rad, source.max_range_m)


class Footprint:
    """The robot's outline in base_link: boundary samples, the fastest point of a twist, and inside tests."""

    def __init__(self, robot: RobotConfig) -> None:
        self.polygon = np.asarray(robot.polygon, dtype=float) if robot.polygon else None
        if self.polygon is None:
            self.radius_m = robot.radius_m
            n = max(16, math.ceil(2 * math.pi * robot.radius_m / _STEP_M))
            a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
            self.boundary = robot.radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)
        else:
            self.radius_m = float(np.max(np.hypot(self.polygon[:, 0], self.polygon[:, 1])))
            pts = []
            for p, q in zip(self.polygon, np.roll(self.polygon, -1, axis=0)):
                k = max(1, math.ceil(float(np.hypot(*(q - p))) / _STEP_M))
                pts.extend(p + (q - p) * (i / k) for i in range(k))
            self.boundary = np.asarray(pts)

    def fastest_mps(self, vx: float, vy: float, w: float) -> float:
        """The speed of the footprint's fastest point under the body twist (its corners, or the circle's rim)."""
        if self.polygon is None:
            return math.hypot(vx, vy) + abs(w) * self.radius_m
        px, py = self.polygon[:, 0], self.polygon[:, 1]
        return float(np.max(np.hypot(vx - w * py, vy + w * px)))

    def inside(self, pts: np.ndarray, margin_m: float = 1e-6) -> np.ndarray:
        """Which base_link points lie in the footprint, its outline included (within ``margin_m``)."""
        if self.polygon is None:
            return np.hypot(pts[:, 0], pts[:, 1]) <= self.radius_m + margin_m
        x, y = pts[:, 0:1], pts[:, 1:2]
        x0, y0 = self.polygon[:, 0], self.polygon[:, 1]
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        crosses = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / np.where(y1 == y0, 1e-12, y1 - y0) + x0)
        inside = np.count_nonzero(crosses, axis=1) % 2 == 1
        return inside | (self.distance(pts) <= margin_m)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Distance of base_link points to the footprint's outline (its boundary samples)."""
        if self.polygon is None:
            return np.abs(np.hypot(pts[:, 0], pts[:, 1]) - self.radius_m)
        d = pts[:, None, :] - self.boundary[None, :, :]
        return np.min(np.hypot(d[..., 0], d[..., 1]), axis=1)


@dataclass(frozen=True)
class Sweep:
    """The sampled sweep of one command: base_link points (now) outside the footprint now, the pose index
    each was reached at (1..n), and the n poses (x, y, heading) along the motion, base_link now."""

    points: np.ndarray
    step: np.ndarray
    poses: np.ndarray
    dt_s: float


def sweep(footprint: Footprint, vx: float, vy: float, w: float, horizon_s: float) -> Sweep:
    """The ground the footprint sweeps over the horizon at the constant twist, minus the footprint now: its
    boundary carried along the exact SE(2) motion, sampled."""
    path_m = footprint.fastest_mps(vx, vy, w) * horizon_s
    if path_m < 1e-6:
        return Sweep(np.empty((0, 2)), np.empty(0, dtype=int), np.empty((0, 3)), horizon_s)
    n = min(_MAX_POSES, max(1, math.ceil(path_m / _STEP_M)))
    t = horizon_s * np.arange(1, n + 1) / n
    th = w * t
    small = np.abs(th) < 1e-9
    w_safe = np.where(small, 1.0, w)
    sin_over = np.where(small, t, np.sin(th) / w_safe)
    cos_over = np.where(small, 0.0, (1.0 - np.cos(th)) / w_safe)
    dx, dy = vx * sin_over - vy * cos_over, vx * cos_over + vy * sin_over
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    bx, by = footprint.boundary[None, :, 0], footprint.boundary[None, :, 1]
    pts = np.stack([c * bx - s * by + dx[:, None], s * bx + c * by + dy[:, None]], axis=-1).reshape(-1, 2)
    step = np.repeat(np.arange(1, n + 1), len(footprint.boundary))
    keep = ~footprint.inside(pts)
    return Sweep(pts[keep], step[keep], np.stack([dx, dy, th], axis=1), horizon_s / n)


def swept_points(footprint: Footprint, vx: float, vy: float, w: float, horizon_s: float) -> np.ndarray:
    """Only the points of ``sweep``."""
    return sweep(footprint, vx, vy, w, horizon_s).points


def _sectors(views) -> np.ndarray:
    return np.array([(r.x, r.y, r.yaw, r.half_fov_rad, r.range_m) for r in views], dtype=float).reshape(-1, 5)


def _in_sectors(pts: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, V) bool: point n in sector v; ``v`` rows are (apex x, apex y, heading, half-angle, reach)."""
    dx = pts[:, None, 0] - v[None, :, 0]
    dy = pts[:, None, 1] - v[None, :, 1]
    dist = np.hypot(dx, dy)
    # within the half-angle of the heading: d . h >= |d| cos(half) (any half-angle up to pi)
    along = dx * np.cos(v[None, :, 2]) + dy * np.sin(v[None, :, 2])
    return (dist <= v[None, :, 4]) & (along >= dist * np.cos(v[None, :, 3]) - 1e-12)


class Coverage:
    """The recent views and the check of a command against them (module docstring). Not thread-safe: the
    service calls it under its lock."""

    def __init__(self, params: CoverageConfig, robot: RobotConfig) -> None:
        self.params = params
        self.footprint = Footprint(robot)
        self._views: deque[CameraView] = deque(maxlen=_MAX_VIEWS)
        self._newest: dict[str, CameraView] = {}
        self._sweeps: dict[tuple[float, float, float], Sweep] = {}
        self.refused_views = 0

    def configure(self, params: CoverageConfig) -> None:
        self.params = params
        self._sweeps.clear()

    def _sweep(self, vx: float, vy: float, w: float) -> Sweep:
        """``sweep`` of this footprint over the horizon, kept for the last few twists: a navigation stack
        repeats the same command for many cycles (cruise, a spin), and the sweep is half the check's cost."""
        key = (vx, vy, w)
        sw = self._sweeps.get(key)
        if sw is None:
            sw = sweep(self.footprint, vx, vy, w, self.params.horizon_s)
            if len(self._sweeps) >= _CACHED_SWEEPS:
                self._sweeps.pop(next(iter(self._sweeps)))
            self._sweeps[key] = sw
        return sw

    def reset(self) -> None:
        """Forget every view (the clock went back: their stamps are of another timeline)."""
        self._views.clear()
        self._newest.clear()

    def record(self, view: CameraView) -> bool:
        """Remember one frame's view; False (and counted) when it is not a sector or is older than the newest
        of its camera."""
        newest = self._newest.get(getattr(view, "camera", None))
        if not valid_view(view) or (newest is not None and view.stamp_s <= newest.stamp_s):
            self.refused_views += 1
            return False
        self._views.append(view)
        self._newest[view.camera] = view
        while self._views[0].stamp_s < view.stamp_s - _KEEP_S:   # older than any max_age_s may ask
            self._views.popleft()
        return True

    def ages(self, now_s: float) -> dict[str, float]:
        """Each camera's age of its newest view."""
        return {name: now_s - v.stamp_s for name, v in sorted(self._newest.items())}

    def _recent(self, now_s: float) -> list[CameraView]:
        oldest = now_s - self.params.max_age_s
        return [v for v in self._views if v.stamp_s >= oldest]

    def seen(self, pts_odom: np.ndarray, robot: RobotState, now_s: float) -> np.ndarray:
        """Which odom-frame points lie in a recent view's sector, or in the near zone in front of a camera."""
        recent = self._recent(now_s)
        ok = np.zeros(len(pts_odom), dtype=bool)
        if not recent or not len(pts_odom):
            return ok
        newest = self._newest_recent(now_s)
        # the newest view of each camera first (it covers most), then the rest for what is left
        ok = np.any(_in_sectors(pts_odom, _sectors(newest)), axis=1)
        if ok.all():
            return ok
        newest_ids = {id(n) for n in newest}
        rest = [r for r in recent if id(r) not in newest_ids]
        if rest:
            left = np.flatnonzero(~ok)
            ok[left] = np.any(_in_sectors(pts_odom[left], _sectors(rest)), axis=1)
        if newest and self.params.near_m > 0 and not ok.all():
            c, s = math.cos(robot.yaw), math.sin(robot.yaw)
            rel = pts_odom - (robot.x, robot.y)
            body = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
            near = self.footprint.distance(body) <= self.params.near_m
            heads = np.array([(math.cos(n.yaw), math.sin(n.yaw)) for n in newest])
            ahead = np.any(rel @ heads.T >= 0.0, axis=1)
            ok |= near & ahead
        return ok

    def _newest_recent(self, now_s: float) -> list[CameraView]:
        oldest = now_s - self.params.max_age_s
        return [n for n in self._newest.values() if n.stamp_s >= oldest]

    def seen_ahead(self, sw: Sweep, robot: RobotState, now_s: float) -> np.ndarray:
        """Which swept points each camera (its newest view, carried along the motion with the robot) will have
        in its sector at least ``lead_s`` before the footprint reaches them."""
        newest = self._newest_recent(now_s)
        lead = max(1, math.ceil(self.params.lead_s / sw.dt_s - 1e-9))
        ok = np.zeros(len(sw.points), dtype=bool)
        if not newest or lead >= len(sw.poses):
            return ok
        c, s = math.cos(robot.yaw), math.sin(robot.yaw)
        cams = []
        for n in newest:   # each camera's sector in base_link now
            rx, ry = n.x - robot.x, n.y - robot.y
            cams.append((c * rx + s * ry, -s * rx + c * ry, n.yaw - robot.yaw, n.half_fov_rad, n.range_m))
        cam = np.array(cams)
        px, py, pth = sw.poses[:, 0:1], sw.poses[:, 1:2], sw.poses[:, 2:3]
        moved = np.stack([px + np.cos(pth) * cam[None, :, 0] - np.sin(pth) * cam[None, :, 1],
                          py + np.sin(pth) * cam[None, :, 0] + np.cos(pth) * cam[None, :, 1],
                          pth + cam[None, :, 2], np.broadcast_to(cam[None, :, 3], (len(sw.poses), len(cam))),
                          np.broadcast_to(cam[None, :, 4], (len(sw.poses), len(cam)))], axis=-1)
        inside = _in_sectors(sw.points, moved.reshape(-1, 5)).reshape(len(sw.points), len(sw.poses), len(cam))
        seen = inside.any(axis=2)
        if self.params.near_m > 0:   # and the near zone, carried the same way
            rx, ry = sw.points[:, None, 0] - px[None, :, 0], sw.points[:, None, 1] - py[None, :, 0]
            ck, sk = np.cos(pth[None, :, 0]), np.sin(pth[None, :, 0])
            body = np.stack([ck * rx + sk * ry, -sk * rx + ck * ry], axis=-1).reshape(-1, 2)
            near = (self.footprint.distance(body) <= self.params.near_m).reshape(len(sw.points), len(sw.poses))
            heads = moved[..., 2]
            ahead = np.any(rx[..., None] * np.cos(heads)[None] + ry[..., None] * np.sin(heads)[None] >= 0.0, axis=2)
            seen |= near & ahead
        pose_step = np.arange(1, len(sw.poses) + 1)
        early = pose_step[None, :] <= (sw.step[:, None] - lead)     # the camera's pose lead_s before
        return np.any(seen & early, axis=1)

    def check(self, cmd: Command, robot: Optional[RobotState], now_s: float) -> Verdict:
        """The command to send for ``cmd`` (already gated) from the pose ``robot`` now (None: unknown, so every
        swept point is unseen)."""
        if not cmd.is_finite():
            return Verdict(True, ZERO, "unknown")
        vx, vy, w = cmd.linear_x, cmd.linear_y, cmd.angular_z
        sw = self._sweep(vx, vy, w)
        local = sw.points
        fastest = self.footprint.fastest_mps(vx, vy, w)
        if not len(local):
            return Verdict(False, cmd, swept_points=0, fastest_mps=fastest)
        if robot is None:
            unseen = np.ones(len(local), dtype=bool)
        else:
            c, s = math.cos(robot.yaw), math.sin(robot.yaw)
            odom = np.stack([robot.x + c * local[:, 0] - s * local[:, 1],
                             robot.y + s * local[:, 0] + c * local[:, 1]], axis=1)
            unseen = ~self.seen(odom, robot, now_s)
            if unseen.any():
                unseen &= ~self.seen_ahead(sw, robot, now_s)
        n_unseen = int(np.count_nonzero(unseen))
        if not n_unseen:
            return Verdict(False, cmd, swept_points=len(local), fastest_mps=fastest)
        mx, my = np.mean(local[unseen], axis=0)
        return Verdict(True, self._limited(cmd, fastest), _direction(float(mx), float(my)), n_unseen, len(local),
                       fastest)

    def _limited(self, cmd: Command, fastest_mps: float) -> Command:
        mode = self.params.unseen
        if mode == "allow":
            return cmd
        if mode == "stop" or not fastest_mps > 0.0:
            return ZERO
        scale = min(1.0, self.params.unseen_speed_mps / fastest_mps)
        return Command(*(v * scale for v in cmd.as_tuple())) if scale < 1.0 else cmd


def _direction(x: float, y: float) -> str:
    """The side of base_link a point lies on: ahead, behind, left or right (by its larger coordinate)."""
    if abs(x) >= abs(y):
        return "ahead" if x >= 0 else "behind"
    return "left" if y > 0 else "right"

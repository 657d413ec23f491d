"""A stand-in navigation stack: a waypoint route and a pure-pursuit follower at a cruise speed.

It plays Nav2's part: it publishes the REQUESTED command (``cmd_vel_smoothed``); the world applies
whatever GATED command comes back from the supervisor. It localises with the true pose (the papers'
robot ran SLAM on a known map), so odometry drift never bends the route.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim.world.world import Cmd, RobotLimits, RobotTruth, ZERO, wrap_angle

Vec2 = tuple[float, float]


class Route:
    """A polyline through waypoints (metres, world frame), measured by arc length ``s``."""

    def __init__(self, waypoints: Sequence[Vec2]) -> None:
        p = np.asarray(waypoints, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2 or not np.all(np.isfinite(p)):
            raise ValueError("a route needs at least two finite (x, y) waypoints")
        seg = np.hypot(*np.diff(p, axis=0).T)
        if np.any(seg < 1e-6):
            raise ValueError("consecutive waypoints must differ")
        self.points = p
        self.cum_s = np.concatenate(([0.0], np.cumsum(seg)))

    @classmethod
    def loop(cls, corners: Sequence[Vec2], laps: int = 1) -> "Route":
        """A closed circuit through ``corners`` (start = first corner), driven ``laps`` times."""
        if laps < 1:
            raise ValueError("laps must be at least 1")
        c = [tuple(map(float, q)) for q in corners]
        return cls(c * laps + [c[0]])

    @property
    def length_m(self) -> float:
        return float(self.cum_s[-1])

    def point_at(self, s: float) -> Vec2:
        s = min(max(s, 0.0), self.length_m)
        i = min(int(np.searchsorted(self.cum_s, s, side="right")) - 1, len(self.points) - 2)
        a = (s - self.cum_s[i]) / (self.cum_s[i + 1] - self.cum_s[i])
        q = self.points[i] + a * (self.points[i + 1] - self.points[i])
        return float(q[0]), float(q[1])

    def heading_at(self, s: float) -> float:
        s = min(max(s, 0.0), self.length_m)
        i = min(int(np.searchsorted(self.cum_s, s, side="right")) - 1, len(self.points) - 2)
        d = self.points[i + 1] - self.points[i]
        return math.atan2(d[1], d[0])

    def project(self, xy: Vec2, s_hint: float, window_m: float) -> float:
        """Arc length of the route point nearest ``xy`` within [s_hint - 0.5, s_hint + window_m]."""
        lo, hi = max(0.0, s_hint - 0.5), min(self.length_m, s_hint + window_m)
        best_s, best_d = s_hint, math.inf
        i0 = max(int(np.searchsorted(self.cum_s, lo, side="right")) - 1, 0)
        for i in range(i0, len(self.points) - 1):
            if self.cum_s[i] > hi:
                break
            a, b = self.points[i], self.points[i + 1]
            ab = b - a
            u = float(np.clip(np.dot(np.subtract(xy, a), ab) / float(ab @ ab), 0.0, 1.0))
            s = float(np.clip(self.cum_s[i] + u * (self.cum_s[i + 1] - self.cum_s[i]), lo, hi))
            q = self.point_at(s)
            d = math.hypot(xy[0] - q[0], xy[1] - q[1])
            if d < best_d:
                best_s, best_d = s, d
        return best_s


#: The papers' office navigation loop, reduced to a rectangle of corridors (12 m x 6 m).
OFFICE_LOOP: tuple[Vec2, ...] = ((0.0, 0.0), (12.0, 0.0), (12.0, 6.0), (0.0, 6.0))


@dataclass(frozen=True)
class NavigatorConfig:
    cruise_mps: float = 0.5
    lookahead_m: float = 0.8
    goal_tolerance_m: float = 0.15
    max_yaw_rate_radps: float = 1.0
    goal_decel_mps2: float = 0.5
    turn_in_place_rad: float = 1.2

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"NavigatorConfig.{name} must be positive, got {value!r}")


class _Driver:
    """What the runner reads of any driver: metres travelled (``s_m``) and when it finished (then zero for ever)."""

    def __init__(self) -> None:
        self.s_m = 0.0
        self.finished_t_s: float | None = None

    @property
    def finished(self) -> bool:
        return self.finished_t_s is not None


class Navigator(_Driver):
    """Pure pursuit along the route: steer at a look-ahead point, cruise, slow on sharp turns and
    towards the goal, then request zero for ever once the goal is reached."""

    def __init__(self, route: Route, config: NavigatorConfig = NavigatorConfig(),
                 limits: RobotLimits = RobotLimits()) -> None:
        if config.cruise_mps > limits.max_speed_mps:
            raise ValueError(f"cruise {config.cruise_mps} m/s exceeds the robot's {limits.max_speed_mps} m/s")
        super().__init__()
        self.route, self.config = route, config

    def command(self, pose: RobotTruth) -> Cmd:
        """The requested command for the robot at ``pose`` (localisation = true pose)."""
        if self.finished:
            return ZERO
        cfg, route = self.config, self.route
        self.s_m = route.project((pose.x, pose.y), self.s_m, window_m=cfg.lookahead_m + 1.0)
        gx, gy = route.point_at(route.length_m)
        to_goal = route.length_m - self.s_m
        if to_goal < cfg.goal_tolerance_m and math.hypot(gx - pose.x, gy - pose.y) < cfg.goal_tolerance_m:
            self.finished_t_s = pose.t_s
            return ZERO
        tx, ty = route.point_at(self.s_m + cfg.lookahead_m)
        dist = math.hypot(tx - pose.x, ty - pose.y)
        alpha = wrap_angle(math.atan2(ty - pose.y, tx - pose.x) - pose.yaw)
        # v limited by the distance left: v = sqrt(2 a d) (arrive at the goal at rest).
        v = min(cfg.cruise_mps, math.sqrt(2.0 * cfg.goal_decel_mps2 * max(to_goal, 0.0)) + 0.05)
        if abs(alpha) > cfg.turn_in_place_rad:
            return Cmd(0.0, math.copysign(cfg.max_yaw_rate_radps, alpha))
        # Pure pursuit: curvature k = 2 sin(alpha) / L, w = v k, slowing so |w| stays within its limit.
        k = 2.0 * math.sin(alpha) / max(dist, 1e-6)
        w = v * k
        if abs(w) > cfg.max_yaw_rate_radps:
            v *= cfg.max_yaw_rate_radps / abs(w)
            w = math.copysign(cfg.max_yaw_rate_radps, w)
        return Cmd(v, w)


@dataclass(frozen=True)
class Behaviour:
    """One of Nav2's behaviours as a constant twist held until the robot has moved ``distance_m`` (BackUp,
    DriveOnHeading) or turned ``angle_rad`` (Spin), measured on the true pose from where it began."""

    v_mps: float = 0.0
    w_radps: float = 0.0
    distance_m: float = 0.0
    angle_rad: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(x) for x in vars(self).values()) or (self.distance_m <= 0) == (self.angle_rad <= 0):
            raise ValueError("a behaviour moves a positive distance_m or turns a positive angle_rad, one of the two")


def back_up(distance_m: float, speed_mps: float) -> Behaviour:
    return Behaviour(v_mps=-abs(speed_mps), distance_m=distance_m)


def spin(angle_rad: float, w_radps: float) -> Behaviour:
    return Behaviour(w_radps=math.copysign(abs(w_radps), angle_rad), angle_rad=abs(angle_rad))


def drive_on_heading(distance_m: float, speed_mps: float) -> Behaviour:
    return Behaviour(v_mps=abs(speed_mps), distance_m=distance_m)


class Scripted(_Driver):
    """Nav2's behaviour server in place of the route follower: the behaviours in turn, then zero for ever.
    Same face as ``Navigator``: ``command`` and the ``_Driver`` fields."""

    def __init__(self, behaviours: Sequence[Behaviour]) -> None:
        if not behaviours:
            raise ValueError("a script needs at least one behaviour")
        super().__init__()
        self.behaviours = tuple(behaviours)
        self._i, self._from = 0, None
        self._turned, self._last_yaw = 0.0, None

    def command(self, pose: RobotTruth) -> Cmd:
        if self.finished:
            return ZERO
        if self._from is None:
            self._from, self._turned, self._last_yaw = (pose.x, pose.y), 0.0, pose.yaw
        b = self.behaviours[self._i]
        self._turned += abs(wrap_angle(pose.yaw - self._last_yaw))
        self._last_yaw = pose.yaw
        moved = math.hypot(pose.x - self._from[0], pose.y - self._from[1])
        if (b.distance_m > 0 and moved >= b.distance_m) or (b.angle_rad > 0 and self._turned >= b.angle_rad):
            self.s_m += moved
            self._i, self._from = self._i + 1, None
            if self._i == len(self.behaviours):
                self.finished_t_s = pose.t_s
                return ZERO
            return self.command(pose)
        return Cmd(b.v_mps, b.w_radps)

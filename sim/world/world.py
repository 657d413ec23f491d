"""The simulated world at simulated time: a unicycle robot among static objects and moving actors.

The world knows the truth (where the robot and every actor really are); everything the supervisor
sees comes out of it through odometry (``sim.world.odometry``) and a sensor (``sim.sensors.token_sensor`` or the
synthetic camera). Frames: the world frame is x, y on the ground plane, metres; the odometry frame
coincides with it at t = 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

from sim.world.actors import Actor, ActorState
from supervisor.config import RobotConfig

ROBOT_RADIUS_M = RobotConfig.model_fields["radius_m"].default


@dataclass(frozen=True)
class Cmd:
    """A planar velocity command (geometry_msgs/Twist reduced to linear.x and angular.z)."""

    v_mps: float = 0.0
    w_radps: float = 0.0

    def is_zero(self, eps: float = 1e-6) -> bool:
        return abs(self.v_mps) <= eps and abs(self.w_radps) <= eps

    @property
    def finite(self) -> bool:
        return math.isfinite(self.v_mps) and math.isfinite(self.w_radps)


ZERO = Cmd()


@dataclass(frozen=True)
class RobotLimits:
    """What the base can physically do (a P3-AT class differential-drive robot) and its footprint."""

    max_speed_mps: float = 1.0
    max_reverse_mps: float = 0.3
    max_yaw_rate_radps: float = 1.5
    max_accel_mps2: float = 0.8
    max_decel_mps2: float = 1.5
    max_yaw_accel_radps2: float = 3.0
    radius_m: float = ROBOT_RADIUS_M   # the config's robot.radius_m: what the supervisor believes is what it is

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0) and not (name == "max_reverse_mps" and value == 0):
                raise ValueError(f"RobotLimits.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class RobotTruth:
    """The robot's true pose (world frame) and true body-frame speeds at ``t_s``."""

    t_s: float
    x: float
    y: float
    yaw: float
    v_mps: float = 0.0
    w_radps: float = 0.0


def _ramp(current: float, target: float, up: float, down: float, dt_s: float) -> float:
    """Move ``current`` towards ``target``: by at most ``up*dt`` when speeding up, ``down*dt`` when slowing."""
    speeding_up = target * current >= 0 and abs(target) > abs(current)
    step = (up if speeding_up else down) * dt_s
    return current + max(-step, min(step, target - current))


class Unicycle:
    """The base: follows a velocity command within speed, acceleration and yaw-rate limits.

    A non-finite command is treated as zero (fail closed). The pose integrates the exact arc of the
    mean speeds over the step, so a constant command traces a circle without drift.
    """

    def __init__(self, limits: RobotLimits, start: RobotTruth) -> None:
        self.limits = limits
        self.state = start

    def step(self, cmd: Cmd, dt_s: float) -> RobotTruth:
        if not dt_s > 0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        lim, s = self.limits, self.state
        if not cmd.finite:
            cmd = ZERO
        v_target = max(-lim.max_reverse_mps, min(lim.max_speed_mps, cmd.v_mps))
        w_target = max(-lim.max_yaw_rate_radps, min(lim.max_yaw_rate_radps, cmd.w_radps))
        v = _ramp(s.v_mps, v_target, lim.max_accel_mps2, lim.max_decel_mps2, dt_s)
        w = _ramp(s.w_radps, w_target, lim.max_yaw_accel_radps2, lim.max_yaw_accel_radps2, dt_s)
        v_mean, w_mean = (s.v_mps + v) / 2.0, (s.w_radps + w) / 2.0
        x, y, yaw = integrate_arc(s.x, s.y, s.yaw, v_mean, w_mean, dt_s)
        self.state = RobotTruth(s.t_s + dt_s, x, y, yaw, v, w)
        return self.state


def integrate_arc(x: float, y: float, yaw: float, v: float, w: float, dt_s: float) -> tuple[float, float, float]:
    """Exact unicycle motion for constant (v, w) over dt: a straight line when w is ~0, else an arc."""
    dyaw = w * dt_s
    if abs(dyaw) < 1e-9:
        return x + v * dt_s * math.cos(yaw), y + v * dt_s * math.sin(yaw), yaw
    r = v / w
    x += r * (math.sin(yaw + dyaw) - math.sin(yaw))
    y -= r * (math.cos(yaw + dyaw) - math.cos(yaw))
    return x, y, wrap_angle(yaw + dyaw)


def wrap_angle(a: float) -> float:
    """Angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0:
        a += 2.0 * math.pi
    return a - math.pi


class World:
    """The robot, the static objects and the actors, stepped at simulated time."""

    def __init__(self, limits: RobotLimits, start: RobotTruth, actors: Iterable[Actor] = ()) -> None:
        self.robot = Unicycle(limits, start)
        self.actors: tuple[Actor, ...] = tuple(actors)
        names = [a.name for a in self.actors]
        if len(set(names)) != len(names):
            raise ValueError(f"actor names must be unique, got {names}")

    @property
    def t_s(self) -> float:
        return self.robot.state.t_s

    @property
    def truth(self) -> RobotTruth:
        return self.robot.state

    def actors_at(self, t_s: float | None = None) -> list[ActorState]:
        """The true state of every actor present at ``t_s`` (default: now)."""
        t = self.t_s if t_s is None else t_s
        states = (a.state_at(t) for a in self.actors)
        return [s for s in states if s is not None]

    def step(self, cmd: Cmd, dt_s: float) -> RobotTruth:
        """Apply the (gated) command for one step; actors move by themselves with time."""
        return self.robot.step(cmd, dt_s)


def start_pose(x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> RobotTruth:
    return RobotTruth(0.0, float(x), float(y), float(yaw))


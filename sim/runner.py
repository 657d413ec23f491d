"""The simulation loop: world, navigator, odometry and sensor around a pluggable supervisor.

Each step of ``dt_s``: odometry is sampled from the true motion; at the camera rate a frame is
captured (tokens stamped with the capture time) and delivered ``latency_s`` later (the detector's
latency); the navigator publishes its REQUESTED command; the supervisor returns the GATED command;
the world applies it. The supervisor is any callable

    supervise(requested: Cmd, frame: TokenFrame | None, odom: OdomSample | None, t_s) -> Cmd

where ``frame`` (the tokens and the image stamp) is None on steps without a new frame (a frame with
no tokens is still a frame: the stamp tells the watchdog the camera is alive) and ``odom`` is None on
steps without a new odometry sample. If it has a ``state`` attribute
(a string), that is logged every step. The run ends when the route is finished or at the
scenario's duration.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from perception.types import OdomSample
from sim.runlog import RunLog
from sim.sensors.token_sensor import CameraMount, SensorNoise, TokenFrame, TokenSensor
from sim.world.odometry import Odometry, OdometryNoise
from sim.world.scenarios import Scenario
from sim.world.world import Cmd, World

Supervise = Callable[[Cmd, Optional[TokenFrame], Optional[OdomSample], float], Cmd]


@dataclass(frozen=True)
class RunConfig:
    """Rates and noise of one run; ``seed`` makes it reproducible."""

    seed: int = 0
    dt_s: float = 0.01
    camera_hz: float = 15.0
    latency_s: float = 0.05
    odom_hz: float = 50.0
    duration_s: Optional[float] = None
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    mount: CameraMount = field(default_factory=CameraMount)
    sensor: SensorNoise = field(default_factory=SensorNoise)
    #: a second camera (``CameraMount.facing_back``): its tokens ride in the same frame as ``more``
    rear_mount: Optional[CameraMount] = None
    rear_name: str = "rear"

    def __post_init__(self) -> None:
        for name in ("dt_s", "camera_hz", "odom_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"RunConfig.{name} must be positive, got {v!r}")
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0):
            raise ValueError(f"RunConfig.latency_s must be >= 0, got {self.latency_s!r}")


class _Every:
    """Fires on the first step at or after each multiple of a period (a rate on a fixed-step clock)."""

    def __init__(self, hz: float, dt_s: float) -> None:
        self.period_s, self.next_s, self.eps = 1.0 / hz, 0.0, dt_s * 1e-3

    def due(self, t_s: float) -> bool:
        if t_s + self.eps < self.next_s:
            return False
        while self.next_s <= t_s + self.eps:
            self.next_s += self.period_s
        return True


def run(scenario: Scenario, supervise: Supervise, config: RunConfig = RunConfig(),
        sensor: Optional[Callable] = None) -> RunLog:
    """Run ``scenario`` under ``supervise``; returns the run log.

    ``sensor`` defaults to a ``TokenSensor``; anything with the same ``observe(truth, odom, actors,
    stamp_s) -> tuple[Token, ...]`` (the synthetic camera + real detector pipeline) plugs in instead.

    Long on purpose: one simulation step reads top to bottom (sense, deliver late frames, command, gate, record,
    move), and the recorded columns sit beside the loop that fills them.
    """
    seeds = np.random.SeedSequence(config.seed).spawn(2 if config.rear_mount is None else 3)
    world = World(scenario.limits, scenario.start, scenario.actors)
    nav = scenario.make_navigator()
    odometry = Odometry(scenario.start, config.odometry, np.random.default_rng(seeds[0]))
    sensor = sensor if sensor is not None else TokenSensor(config.mount, config.sensor, np.random.default_rng(seeds[1]))
    rear = None if config.rear_mount is None else \
        TokenSensor(config.rear_mount, config.sensor, np.random.default_rng(seeds[2]))
    mounts = (config.mount,) if rear is None else (config.mount, config.rear_mount)
    duration = config.duration_s if config.duration_s is not None else scenario.duration_s
    camera, odom_clock = _Every(config.camera_hz, config.dt_s), _Every(config.odom_hz, config.dt_s)
    in_flight: deque[tuple[float, TokenFrame]] = deque()
    names = [a.name for a in world.actors]
    rec_t, rec_robot, rec_req, rec_gated, rec_state, rec_odom = [], [], [], [], [], []
    rec_pos, rec_vel, rec_view, frame_t, frame_n = [], [], [], [], []
    n_steps = int(round(duration / config.dt_s))
    for k in range(n_steps + 1):
        t = round(k * config.dt_s, 9)
        truth = world.truth
        sample = odometry.update(truth) if k > 0 else odometry.sample
        odom = sample if odom_clock.due(t) else None
        actors = world.actors_at(t)
        if camera.due(t):
            more = () if rear is None else ((config.rear_name, tuple(rear.observe(truth, sample, actors, t))),)
            in_flight.append((t + config.latency_s, TokenFrame(t, tuple(sensor.observe(truth, sample, actors, t)), more)))
        frame = None
        while in_flight and in_flight[0][0] <= t + 1e-9:
            frame = in_flight.popleft()[1]  # frames arrive in order; one per step at most at sane rates
            frame_t.append(t)
            frame_n.append(len(frame.tokens) + sum(len(toks) for _, toks in frame.more))
        requested = nav.command(truth)
        gated = supervise(requested, frame, odom, t)
        if not isinstance(gated, Cmd):
            raise TypeError(f"supervise must return a sim.world.world.Cmd, got {type(gated).__name__}")
        rec_t.append(t)
        rec_robot.append((truth.x, truth.y, truth.yaw, truth.v_mps, truth.w_radps))
        rec_req.append((requested.v_mps, requested.w_radps))
        rec_gated.append((gated.v_mps, gated.w_radps))
        rec_state.append(str(getattr(supervise, "state", "")))
        rec_odom.append((sample.x, sample.y, sample.yaw))
        by_name = {a.name: a for a in actors}
        rec_pos.append([by_name[n].position if n in by_name else (math.nan, math.nan) for n in names])
        rec_vel.append([by_name[n].velocity if n in by_name else (math.nan, math.nan) for n in names])
        rec_view.append([n in by_name and any(m.in_view(truth, by_name[n]) for m in mounts) for n in names])
        if nav.finished:
            break
        world.step(gated, config.dt_s)
    m = len(names)
    return RunLog(
        scenario=scenario.name, seed=config.seed, dt_s=config.dt_s, robot_radius_m=scenario.limits.radius_m,
        t_s=np.array(rec_t), robot=np.array(rec_robot), requested=np.array(rec_req), gated=np.array(rec_gated),
        state=rec_state, actor_names=names, actor_classes=[a.class_name for a in world.actors],
        actor_radii_m=np.array([a.radius_m for a in world.actors], dtype=float),
        actor_pos=np.array(rec_pos, dtype=float).reshape(len(rec_t), m, 2),
        actor_vel=np.array(rec_vel, dtype=float).reshape(len(rec_t), m, 2),
        odom=np.array(rec_odom), frame_t_s=np.array(frame_t), frame_tokens=np.array(frame_n, dtype=int),
        finished_t_s=rec_t[-1] if nav.finished else None,
        actor_in_view=np.array(rec_view, dtype=bool).reshape(len(rec_t), m))

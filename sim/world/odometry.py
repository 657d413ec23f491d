"""Wheel odometry from the true motion: a drifting integration of noisy wheel speeds.

Noise model (differential drive, track width ``b``): each wheel speed is read as
``v_wheel * (1 + e_side) + n``, with a per-run scale error ``e_side ~ N(0, scale_sigma)`` per wheel
(tyre radius, calibration) and white noise ``n ~ N(0, wheel_sigma_mps)`` per sample (encoder
quantisation, slip), plus a slow yaw-rate bias drawn once per run (``N(0, yaw_bias_sigma_radps)``).
The pose integrates the measured twist, so its error grows with distance and turning, as real
odometry does; the twist itself is what a nav_msgs/Odometry message would carry. The odom frame
coincides with the world frame at t = 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.types import OdomSample
from sim.world.world import RobotTruth, integrate_arc


@dataclass(frozen=True)
class OdometryNoise:
    track_width_m: float = 0.4
    wheel_sigma_mps: float = 0.005
    scale_sigma: float = 0.0005
    yaw_bias_sigma_radps: float = 0.0003

    def __post_init__(self) -> None:
        if not self.track_width_m > 0:
            raise ValueError("track_width_m must be positive")
        for name in ("wheel_sigma_mps", "scale_sigma", "yaw_bias_sigma_radps"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"OdometryNoise.{name} must be >= 0, got {v!r}")

    @classmethod
    def perfect(cls) -> "OdometryNoise":
        return cls(wheel_sigma_mps=0.0, scale_sigma=0.0, yaw_bias_sigma_radps=0.0)


class Odometry:
    """Integrates noisy wheel speeds; ``update`` is called once per world step with the new truth."""

    def __init__(self, start: RobotTruth, noise: OdometryNoise, rng: np.random.Generator) -> None:
        self.noise, self.rng = noise, rng
        self.scale_left = 1.0 + rng.normal(0.0, noise.scale_sigma)
        self.scale_right = 1.0 + rng.normal(0.0, noise.scale_sigma)
        self.yaw_bias_radps = float(rng.normal(0.0, noise.yaw_bias_sigma_radps))
        self.sample = OdomSample(start.t_s, start.x, start.y, start.yaw, 0.0, 0.0)

    def measure(self, truth: RobotTruth) -> tuple[float, float]:
        """The measured body twist (v, w) for the true speeds (one noisy wheel reading each side)."""
        nz, b = self.noise, self.noise.track_width_m
        left = truth.v_mps - truth.w_radps * b / 2.0
        right = truth.v_mps + truth.w_radps * b / 2.0
        left = left * self.scale_left + self.rng.normal(0.0, nz.wheel_sigma_mps)
        right = right * self.scale_right + self.rng.normal(0.0, nz.wheel_sigma_mps)
        return (left + right) / 2.0, (right - left) / b + self.yaw_bias_radps

    def update(self, truth: RobotTruth) -> OdomSample:
        """Advance the odometry pose to ``truth.t_s`` using the measured twist."""
        dt = truth.t_s - self.sample.stamp_s
        if dt < 0:
            raise ValueError(f"odometry time went backwards: {self.sample.stamp_s} -> {truth.t_s}")
        v, w = self.measure(truth)
        s = self.sample
        # Trapezoid over the step: mean of the last and the new measured twist.
        x, y, yaw = integrate_arc(s.x, s.y, s.yaw, (s.v_mps + v) / 2.0, (s.w_radps + w) / 2.0, dt)
        self.sample = OdomSample(truth.t_s, x, y, yaw, v, w)
        return self.sample

"""A fast token-level sensor: ground truth through a camera model to ``perception.types.Token``.

It ends where the camera pipeline ends (detector -> lexical -> Token), so long benchmark runs can
skip image synthesis and the detector. What it models:

* Geometry: a pinhole camera (default 87 x 58 deg, 640 x 480, RealSense D435 depth) mounted on the
  robot (``CameraMount``: camera link in the base frame, REP-103 optical frame z forward, x right,
  y down); an object is seen when its central crop projects into the image and its depth is within
  [min_range_m, max_range_m]. Boxes are the projection of the object's cylinder (radius, height),
  clipped to the image; a box mostly hidden behind a nearer one is occluded.
* Position: the measured point is on the object's front surface (depth comes from the surface the
  camera sees, as in the lexical step): ``surface_fraction`` (0.5) of the footprint radius nearer than
  the centre along the ray (a person's chest is ~0.12 m in front of their axis), at the height of the
  clipped box centre. Noise grows with
  range like a stereo depth camera's: along the optical axis ``sigma_z = base + k_z * z**2``;
  across it ``sigma = base + z * pixel_sigma / f`` (box-centre jitter).
* Misses: detection probability ``detect_prob`` up to ``0.6 * max_range``, falling linearly to
  ``far_detect_prob`` at max range, times the visible fraction of a box clipped by the image edge.
* False positives: Poisson(``false_positive_rate``) per frame, a random class from ``fp_classes``
  at a random pixel and depth, low score, a random histogram peak.
* Appearance: the histogram peak is the actor's grey level (``ActorState.appearance``) plus
  N(0, hist_sigma); ``hist_sum`` / ``valid_points`` count the pixels of the central crop.

The odom-frame position uses the odometry pose at the image stamp (what egomotion does), so the
drift of the odometry shows in the tokens just as it would on the robot.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from pydantic import Field

from perception.egomotion import CameraExtrinsic
from perception.lexical import DepthRange
from perception.types import Box, Intrinsics, OdomSample, Token
from sim.world.actors import CLASS_SHAPES, ActorState
from sim.world.world import RobotTruth

# Optical axes expressed in the camera link frame (x forward, y left, z up): link = M @ optical.
_LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class TokenFrame:
    """One camera frame's tokens and its image stamp (an empty frame still has a stamp: it is news)."""

    stamp_s: float
    tokens: tuple[Token, ...] = ()
    #: the other cameras' tokens of the same instant, by camera name (the sim's cameras are synchronised)
    more: tuple[tuple[str, tuple[Token, ...]], ...] = ()


class CameraMount(CameraExtrinsic, DepthRange):
    """Where the camera sits on the robot and what it sees (defaults: D435 depth on a P3-AT): the config's
    camera mounting and depth range, plus the simulated optics."""

    hfov_deg: float = Field(87.0, gt=0.0, lt=180.0)
    vfov_deg: float = Field(58.0, gt=0.0, lt=180.0)
    width_px: int = Field(640, gt=0)
    height_px: int = Field(480, gt=0)

    @classmethod
    def from_config(cls, camera: "CameraExtrinsic | DepthRange", **overrides) -> "CameraMount":
        """From the config's camera section (mounting and range), the optics as given."""
        return cls(translation_m=tuple(camera.translation_m), rpy_rad=tuple(camera.rpy_rad),
                   min_range_m=camera.min_range_m, max_range_m=camera.max_range_m, **overrides)

    def facing_back(self) -> "CameraMount":
        """The same camera at the back of the robot, looking backwards (x mirrored, yaw turned by pi)."""
        tx, ty, tz = self.translation_m
        roll, pitch, yaw = self.rpy_rad
        return self.model_copy(update={"translation_m": (-tx, -ty, tz),
                                       "rpy_rad": (roll, pitch, math.atan2(math.sin(yaw + math.pi),
                                                                           math.cos(yaw + math.pi)))})

    @property
    def half_fov_rad(self) -> float:
        """Half the horizontal field of view: the ground sector's half-angle (perception.types.CameraView)."""
        return math.radians(self.hfov_deg) / 2.0

    @property
    def intrinsics(self) -> Intrinsics:
        fx = (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        fy = (self.height_px / 2.0) / math.tan(math.radians(self.vfov_deg) / 2.0)
        return Intrinsics(fx, fy, self.width_px / 2.0, self.height_px / 2.0, self.width_px, self.height_px)

    @property
    def base_from_optical(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) with p_base = R @ p_optical + t."""
        return _rpy(*self.rpy_rad) @ _LINK_FROM_OPTICAL, np.asarray(self.translation_m, dtype=float)

    def in_view(self, truth: RobotTruth, a: ActorState) -> bool:
        """Whether the centre of ``a`` (at half its height) is inside the field of view and the depth range:
        pure geometry, no detection luck (metrics use it for when a hazard became observable)."""
        R, t = self.base_from_optical
        c, s = math.cos(truth.yaw), math.sin(truth.yaw)
        dx, dy = a.position[0] - truth.x, a.position[1] - truth.y
        x, y, z = R.T @ (np.array([c * dx + s * dy, -s * dx + c * dy, a.height_m / 2.0]) - t)
        if not self.min_range_m <= z <= self.max_range_m:
            return False
        return (abs(math.atan2(x, z)) <= math.radians(self.hfov_deg) / 2.0
                and abs(math.atan2(y, z)) <= math.radians(self.vfov_deg) / 2.0)


@dataclass(frozen=True)
class SensorNoise:
    base_sigma_m: float = 0.01
    depth_k_per_m: float = 0.0025
    pixel_sigma: float = 2.0
    detect_prob: float = 0.95
    far_detect_prob: float = 0.7
    false_positive_rate: float = 0.05
    fp_classes: tuple[str, ...] = ("person", "chair", "bottle")
    hist_sigma: float = 3.0
    crop_fraction: float = 0.2
    surface_bias: bool = True
    surface_fraction: float = 0.5
    occlusion: bool = True

    def __post_init__(self) -> None:
        for name in ("base_sigma_m", "depth_k_per_m", "pixel_sigma", "false_positive_rate", "hist_sigma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"SensorNoise.{name} must be >= 0, got {v!r}")
        for name in ("detect_prob", "far_detect_prob", "crop_fraction", "surface_fraction"):
            v = getattr(self, name)
            if not 0 <= v <= 1:
                raise ValueError(f"SensorNoise.{name} must be in [0, 1], got {v!r}")

    @classmethod
    def perfect(cls) -> "SensorNoise":
        """No noise, no misses, no false positives, no surface bias (for geometry tests)."""
        return cls(0.0, 0.0, 0.0, 1.0, 1.0, 0.0, hist_sigma=0.0, surface_bias=False)

    def sigmas(self, z_m: float, fx: float, fy: float) -> tuple[float, float, float]:
        """1-sigma noise (x, y, z) in the optical frame at depth ``z_m``."""
        return (self.base_sigma_m + z_m * self.pixel_sigma / fx, self.base_sigma_m + z_m * self.pixel_sigma / fy,
                self.base_sigma_m + self.depth_k_per_m * z_m * z_m)


class TokenSensor:
    """Ground-truth actors -> the tokens one camera frame would yield (see the module docstring)."""

    def __init__(self, mount: CameraMount = CameraMount(), noise: SensorNoise = SensorNoise(),
                 rng: Optional[np.random.Generator] = None) -> None:
        self.mount, self.noise = mount, noise
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.k = mount.intrinsics
        self.R_bo, self.t_bo = mount.base_from_optical
        #: For each token of the last frame, the actor it came from (None = false positive).
        self.last_sources: tuple[Optional[str], ...] = ()

    # -- frames -----------------------------------------------------------------------------------
    def to_optical(self, truth: RobotTruth, p_world: np.ndarray) -> np.ndarray:
        c, s = math.cos(truth.yaw), math.sin(truth.yaw)
        dx, dy = p_world[0] - truth.x, p_world[1] - truth.y
        p_base = np.array([c * dx + s * dy, -s * dx + c * dy, p_world[2]])
        return self.R_bo.T @ (p_base - self.t_bo)

    def to_odom(self, odom: OdomSample, p_opt: np.ndarray) -> tuple[float, float, float]:
        p_base = self.R_bo @ p_opt + self.t_bo
        c, s = math.cos(odom.yaw), math.sin(odom.yaw)
        return (float(odom.x + c * p_base[0] - s * p_base[1]), float(odom.y + s * p_base[0] + c * p_base[1]),
                float(p_base[2]))

    def project(self, p_opt: np.ndarray) -> tuple[float, float]:
        k = self.k
        return k.fx * p_opt[0] / p_opt[2] + k.cx, k.fy * p_opt[1] / p_opt[2] + k.cy

    # -- one frame --------------------------------------------------------------------------------
    def observe(self, truth: RobotTruth, odom: OdomSample, actors: Sequence[ActorState],
                stamp_s: float) -> tuple[Token, ...]:
        """The tokens of one frame captured at ``stamp_s`` by a camera on the robot at ``truth``."""
        seen = []
        for a in actors:
            v = self._visible(truth, a)
            if v is not None:
                seen.append(v)
        seen.sort(key=lambda item: item[1][2])
        tokens: list[Token] = []
        sources: list[Optional[str]] = []
        boxes: list[tuple[float, float, float, float]] = []
        for a, axis_opt, full, clipped in seen:
            occluded = self.noise.occlusion and any(
                b[0] <= (full[0] + full[2]) / 2 <= b[2] and b[1] <= (full[1] + full[3]) / 2 <= b[3] for b in boxes)
            boxes.append(clipped)
            if occluded:
                continue
            if self.rng.random() >= self._detect_prob(axis_opt[2], full, clipped):
                continue
            tokens.append(self._token(a.class_name, a.appearance, axis_opt, a.radius_m, clipped, odom, stamp_s,
                                      float(np.clip(self.rng.normal(0.8, 0.08), 0.35, 0.99))))
            sources.append(a.name)
        for _ in range(self.rng.poisson(self.noise.false_positive_rate) if self.noise.false_positive_rate else 0):
            tok = self._false_positive(odom, stamp_s)
            if tok is not None:
                tokens.append(tok)
                sources.append(None)
        self.last_sources = tuple(sources)
        return tuple(tokens)

    def _visible(self, truth: RobotTruth, a: ActorState):
        m, k = self.mount, self.k
        axis = self.to_optical(truth, np.array([a.position[0], a.position[1], a.height_m / 2.0]))
        z = axis[2]
        if not m.min_range_m <= z <= m.max_range_m:
            return None
        top = self.to_optical(truth, np.array([a.position[0], a.position[1], a.height_m]))
        bottom = self.to_optical(truth, np.array([a.position[0], a.position[1], 0.0]))
        u, _ = self.project(axis)
        half_w = k.fx * a.radius_m / z
        v_top, v_bottom = self.project(top)[1], self.project(bottom)[1]
        full = (u - half_w, v_top, u + half_w, v_bottom)
        clipped = (max(full[0], 0.0), max(full[1], 0.0), min(full[2], float(m.width_px)),
                   min(full[3], float(m.height_px)))
        if clipped[2] - clipped[0] < 2.0 or clipped[3] - clipped[1] < 2.0:
            return None
        cu, cv = (clipped[0] + clipped[2]) / 2.0, (clipped[1] + clipped[3]) / 2.0
        if not (0 <= cu < m.width_px and 0 <= cv < m.height_px):
            return None
        return a, axis, full, clipped

    def _detect_prob(self, z_m: float, full, clipped) -> float:
        n, far = self.noise, self.mount.max_range_m
        knee = 0.6 * far
        p = n.detect_prob if z_m <= knee else n.detect_prob + (n.far_detect_prob - n.detect_prob) * (z_m - knee) / (far - knee)
        area_full = (full[2] - full[0]) * (full[3] - full[1])
        area = (clipped[2] - clipped[0]) * (clipped[3] - clipped[1])
        return p * min(1.0, area / area_full / 0.5) if area_full > 0 else 0.0

    def _token(self, class_name: str, appearance: int, axis_opt: np.ndarray, radius_m: float, box, odom: OdomSample,
               stamp_s: float, score: float) -> Token:
        n, k, rng = self.noise, self.k, self.rng
        cu, cv = (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0
        p = axis_opt.copy()
        p[1] = (cv - k.cy) * p[2] / k.fy  # the crop centre's height, not the axis' mid-height
        if n.surface_bias:
            shrink = max(0.1, 1.0 - n.surface_fraction * radius_m / math.hypot(p[0], p[2]))
            p[0] *= shrink
            p[2] *= shrink
        p += rng.normal(0.0, 1.0, 3) * np.array(n.sigmas(max(p[2], 0.0), k.fx, k.fy))
        w, h = box[2] - box[0], box[3] - box[1]
        jitter = rng.normal(0.0, n.pixel_sigma, 2)
        crop_px = max(1, int(round(n.crop_fraction * w) * round(n.crop_fraction * h)))
        peak = int(np.clip(round(appearance + rng.normal(0.0, n.hist_sigma)), 0, 255))
        return Token(class_name, score, Box(float(cu + jitter[0]), float(cv + jitter[1]), float(w), float(h)),
                     float(stamp_s), (float(p[0]), float(p[1]), float(p[2])), self.to_odom(odom, p), peak,
                     float(crop_px), crop_px)

    def _false_positive(self, odom: OdomSample, stamp_s: float) -> Optional[Token]:
        m, k, rng = self.mount, self.k, self.rng
        cls = str(rng.choice(self.noise.fp_classes))
        r, h = CLASS_SHAPES.get(cls, (0.3, 1.0))
        z = float(rng.uniform(max(m.min_range_m, 0.5), 0.8 * m.max_range_m))
        u, v = float(rng.uniform(0, m.width_px)), float(rng.uniform(0, m.height_px))
        w_px, h_px = k.fx * 2 * r / z, k.fy * h / z
        box = (max(u - w_px / 2, 0.0), max(v - h_px / 2, 0.0), min(u + w_px / 2, float(m.width_px)),
               min(v + h_px / 2, float(m.height_px)))
        p = np.array([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z])
        return self._token(cls, int(rng.integers(0, 256)), p, 0.0, box, odom, stamp_s, float(rng.uniform(0.3, 0.5)))

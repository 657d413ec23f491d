"""The value types that flow through the pipeline, defined once.

Data flows one way: Token (one object in one frame) -> Track (one object over time)
-> Prediction / Forecast (where it will be) -> policies.Decision. Frames: positions are metres
in the odom frame (x forward, y left, ground plane) unless a name says ``_cam``.
"""
from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass, field
from typing import Optional, Protocol, Sequence

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Box:
    """An axis-aligned detection box in image pixels (centre, size)."""

    cx: float
    cy: float
    w: float
    h: float

    @classmethod
    def from_corners(cls, x1: float, y1: float, x2: float, y2: float) -> "Box":
        return cls((x1 + x2) / 2.0, (y1 + y2) / 2.0, x2 - x1, y2 - y1)

    @property
    def corners(self) -> tuple[float, float, float, float]:
        return (self.cx - self.w / 2, self.cy - self.h / 2, self.cx + self.w / 2, self.cy + self.h / 2)


@dataclass(frozen=True)
class Detection:
    """One detector output: a box, a class name and a score, in pixels of the original image."""

    box: Box
    class_name: str
    score: float


@dataclass(frozen=True)
class Token:
    """One detected object in one frame: the papers' lexical output.

    ``position_cam`` is metres in the camera optical frame (z forward); ``position`` is the same point
    in the odom frame. Both are None when the box crop held no valid depth: such a token is kept
    for the image but never tracked.
    """

    class_name: str
    score: float
    box: Box
    stamp_s: float
    position_cam: Optional[Vec3] = None
    position: Optional[Vec3] = None
    hist_peak: int = 0
    hist_sum: float = 0.0
    valid_points: int = 0

    @property
    def has_position(self) -> bool:
        return self.position is not None


class TrackState(str, enum.Enum):
    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"
    LOST = "lost"


@dataclass(frozen=True)
class Track:
    """One object over time: the papers' syntax output, in the odom frame.

    Velocity is relative to the ground (robot motion already removed by working in odom).
    ``heading_rad`` is atan2(vy, vx); ``accel_mps2`` is the acceleration along the heading,
    ``accel`` the vector. ``covariance`` is the 2x2 position covariance (m^2), row-major.

    ``moving`` is the tracker's motion-significance verdict: False when the estimated velocity is no
    larger than what sensor noise alone makes a still object read; ``velocity`` and ``accel`` are then
    reported as zero and predictors keep the object where it is. ``filter_velocity`` is the filter's raw
    velocity estimate whatever the verdict (None: the tracker has no separate one, e.g. ``paper``).
    ``measured`` is the position of the token its last measurement came from (None: not known), what the
    adaptive predictor learns from.
    """

    id: int
    class_name: str
    dynamic: bool
    alive: bool
    state: TrackState
    position: Vec2
    velocity: Vec2
    accel: Vec2
    covariance: tuple[float, float, float, float]
    hits: int
    misses: int
    age_s: float
    last_stamp_s: float
    hist_peak: int = 0
    z_m: float = 0.0
    moving: bool = True
    filter_velocity: Optional[Vec2] = None
    measured: Optional[Vec2] = None

    @property
    def speed_mps(self) -> float:
        return math.hypot(*self.velocity)

    @property
    def heading_rad(self) -> float:
        return math.atan2(self.velocity[1], self.velocity[0])

    @property
    def accel_mps2(self) -> float:
        """Scalar acceleration along the heading (positive = speeding up)."""
        s = self.speed_mps
        if s < 1e-9:
            return 0.0
        return (self.accel[0] * self.velocity[0] + self.accel[1] * self.velocity[1]) / s


@dataclass(frozen=True)
class RobotState:
    """The robot's pose in odom and its body-frame speeds (the papers' LVS / AVS)."""

    x: float
    y: float
    yaw: float
    v_mps: float = 0.0
    w_radps: float = 0.0
    stamp_s: float = 0.0


@dataclass(frozen=True)
class Prediction:
    """Where one track will be ``horizon_s`` from now, and whether that is a collision."""

    track_id: int
    horizon_s: float
    position: Vec2
    sigma_m: float
    robot_position: Vec2
    distance_m: float
    collision: bool


@dataclass(frozen=True)
class Forecast:
    """All predictions of one track plus its closest point of approach over [0, max horizon]."""

    track_id: int
    predictions: tuple[Prediction, ...]
    cpa_time_s: float
    cpa_distance_m: float
    cpa_collision: bool
    threshold_m: float

    @property
    def collision(self) -> bool:
        return self.cpa_collision or any(p.collision for p in self.predictions)


class Tracker(Protocol):
    """Turns the tokens of one frame into the current tracks. Implementations: ``paper``, ``kalman``."""

    def update(self, tokens: Sequence[Token], stamp_s: float, visible=None) -> list[Track]:
        """Consume one frame's tokens (odom frame) and return the live tracks. ``visible(x, y) -> bool``
        (several cameras): a track where this frame's camera could not look is not counted missed."""

    def reset(self) -> None:
        """Forget every track (odometry jump, clock going backwards)."""


class Predictor(Protocol):
    """Extrapolates a track's position to a horizon. Implementations: ``cv``, ``paper``, ``damped``."""

    def predict(self, track: Track, horizon_s: float) -> tuple[Vec2, float]:
        """Return (position, 1-sigma uncertainty in metres) ``horizon_s`` ahead."""


@dataclass(frozen=True)
class CameraView:
    """The ground one camera saw on one frame, in the odom frame: a sector with its apex at the camera
    (``x``, ``y``), facing ``yaw``, ``half_fov_rad`` either side (from camera_info: atan(w / 2 fx)) and
    reaching ``range_m`` (the far end of its depth range). Coverage (supervisor/coverage.py) remembers
    these to tell ground seen lately from ground no camera has looked at."""

    camera: str
    stamp_s: float
    x: float
    y: float
    yaw: float
    half_fov_rad: float
    range_m: float


@dataclass(frozen=True)
class Frame:
    """What the perception pipeline produced for one camera frame.

    With several cameras each frame is one camera's (``view.camera``); their tracks are one tracker's.
    ``detected`` False: a coasted frame (``detector.max_rate_hz``): the detector did not run on it, so it
    has no tokens, and its tracks are the last detected frame's, moved to this stamp at their velocity
    (each track's ``last_stamp_s`` still says when it was last measured).
    """

    stamp_s: float
    tokens: tuple[Token, ...]
    tracks: tuple[Track, ...]
    forecasts: tuple[Forecast, ...]
    robot: Optional[RobotState] = None
    timings_ms: dict = field(default_factory=dict)
    detected: bool = True
    view: Optional[CameraView] = None   # which camera took it and the ground it saw (None: not known)


@dataclass(frozen=True)
class OdomSample:
    """One odometry reading: the base pose in odom (metres, radians) and its body-frame twist.

    What ``perception.egomotion.Egomotion.add`` consumes (nav_msgs/Odometry, reduced to the plane).
    """

    stamp_s: float
    x: float
    y: float
    yaw: float
    v_mps: float = 0.0
    w_radps: float = 0.0


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the (depth-aligned) colour image, pixels; ``width``/``height`` 0 = unknown.

    Pixel (u, v) sees the ray ((u - cx) / fx, (v - cy) / fy, 1) in the camera optical frame.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ValueError(f"Intrinsics.{name}: expected a finite number, got {v!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"Intrinsics: focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width < 0 or self.height < 0:
            raise ValueError(f"Intrinsics: negative image size {self.width}x{self.height}")

    @classmethod
    def from_k(cls, k: Sequence[float], width: int = 0, height: int = 0) -> "Intrinsics":
        """From a CameraInfo-style row-major 3x3 K: [fx 0 cx, 0 fy cy, 0 0 1]."""
        if len(k) != 9:
            raise ValueError(f"Intrinsics.from_k: K must hold 9 numbers, got {len(k)}")
        return cls(float(k[0]), float(k[4]), float(k[2]), float(k[5]), int(width), int(height))

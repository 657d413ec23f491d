"""The one configuration model: YAML file, ROS parameters, CLI and REST API all validate through it.

One sub-model per concern inside ``Config``. Every model forbids unknown keys, so a typo is an error
that names the key, at start or at PATCH, never deep inside a callback.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, Optional

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from perception.classes import TABLE_I_ALIVE, TABLE_I_DYNAMIC

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "config" / "default.yaml"


class _Model(BaseModel):
    # NaN / inf are never a setting: refused in every field (a NaN camera offset would pass every bound)
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class ConfigError(ValueError):
    """A configuration value was rejected; the message names the key and the reason."""


class CameraConfig(_Model):
    """Camera mounting (camera optical frame -> robot base) and usable depth range."""

    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.5)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    min_range_m: float = Field(0.3, ge=0.0, le=100.0)
    max_range_m: float = Field(6.0, gt=0.0, le=100.0)
    sync_slop_s: float = Field(0.02, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _range_ordered(self) -> "CameraConfig":
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be below max_range_m")
        return self


class DetectorConfig(_Model):
    model_path: Optional[str] = None
    layout: Literal["auto", "yolox", "yolov8", "yolov5"] = "auto"
    input_size: int = Field(416, ge=32, le=4096, multiple_of=32)
    score_threshold: float = Field(0.3, gt=0.0, le=1.0)
    iou_threshold: float = Field(0.45, gt=0.0, le=1.0)
    classes: Optional[list[str]] = None
    intra_op_threads: int = Field(2, ge=1, le=64)
    providers: list[str] = Field(default_factory=lambda: ["CPUExecutionProvider"])


class LexicalConfig(_Model):
    """Box -> 3D point (SPEC 3.2). crop_fraction 0.2 is DeepSpatial's +-10 %, 0.6 is I3P's +-30 %."""

    crop_fraction: float = Field(0.2, gt=0.0, le=1.0)
    estimator: Literal["median", "mean"] = "median"
    min_valid_points: int = Field(1, ge=1)
    hist_bins: int = Field(256, ge=2, le=256)


class ClassesConfig(_Model):
    dynamic: list[str] = Field(default_factory=lambda: list(TABLE_I_DYNAMIC))
    alive: list[str] = Field(default_factory=lambda: list(TABLE_I_ALIVE))


class PaperTrackerConfig(_Model):
    """The papers' greedy frame-to-frame association (SPEC 3.3) with its gates as parameters."""

    max_distance_m: float = Field(0.7, gt=0.0, le=10.0)
    min_distance_m: float = Field(0.035, ge=0.0, le=1.0)
    max_hist_diff: int = Field(30, ge=0, le=255)
    max_gap_s: float = Field(0.6, gt=0.0, le=10.0)


class KalmanTrackerConfig(_Model):
    """Kalman filter per track with global gated assignment (perception.tracking.KalmanParams).

    motion_model cv (white acceleration ``accel_noise_mps2``; measured best on UCY) or singer (damped
    constant acceleration, white jerk ``jerk_noise_mps3``, time constant ``accel_damping_s``).
    measurement_model stereo: R from each token's camera depth z, sigma = depth_sigma_base_m +
    max(depth_sigma_k_per_m z^2, bearing_sigma_rad z) (a D435-like stereo camera); fixed, and tokens
    without a camera point: measurement_sigma_m. A track is reported moving only when its velocity is
    significant against what noise makes a still object read (d^2 > motion_chi2, 2 dof; it stays moving
    while d^2 > motion_hold_chi2) and its speed is >= motion_min_speed_mps; else velocity 0 (0: test off).
    motion_test camera: only tracks fed by camera tokens (with a depth point) are tested; all: replayed
    annotations too.
    """

    motion_model: Literal["cv", "singer"] = "cv"
    accel_noise_mps2: float = Field(2.0, gt=0.0, le=100.0)
    jerk_noise_mps3: float = Field(1.0, gt=0.0, le=1000.0)
    accel_damping_s: float = Field(1.0, gt=0.0, le=100.0)
    measurement_sigma_m: float = Field(0.05, gt=0.0, le=5.0)
    gate_chi2: float = Field(13.8, gt=0.0, le=1000.0)
    max_gate_m: float = Field(1.5, gt=0.0, le=20.0)
    max_hist_diff: int = Field(60, ge=0, le=255)
    confirm_hits: int = Field(3, ge=1, le=100)
    max_misses: int = Field(5, ge=1, le=1000)
    max_coast_s: float = Field(1.5, gt=0.0, le=60.0)
    initial_speed_sigma_mps: float = Field(1.5, gt=0.0, le=50.0)
    measurement_model: Literal["fixed", "stereo"] = "fixed"
    depth_sigma_base_m: float = Field(0.01, gt=0.0, le=5.0)
    depth_sigma_k_per_m: float = Field(0.0025, ge=0.0, le=1.0)
    bearing_sigma_rad: float = Field(0.006, ge=0.0, le=1.0)
    motion_chi2: float = Field(5.99, ge=0.0, le=1000.0)
    motion_hold_chi2: float = Field(2.0, ge=0.0, le=1000.0)
    motion_min_speed_mps: float = Field(0.1, ge=0.0, le=10.0)
    motion_test: Literal["camera", "all"] = "camera"


class TrackerConfig(_Model):
    kind: Literal["kalman", "paper"] = "kalman"
    paper: PaperTrackerConfig = Field(default_factory=PaperTrackerConfig)
    kalman: KalmanTrackerConfig = Field(default_factory=KalmanTrackerConfig)


class PredictionConfig(_Model):
    kind: Literal["damped", "cv", "paper"] = "damped"
    horizons_s: list[float] = Field(default_factory=lambda: [1.0, 3.0, 5.0])
    accel_time_constant_s: float = Field(0.5, gt=0.0, le=100.0)
    velocity_time_constant_s: float = Field(30.0, gt=0.0, le=1.0e6)
    max_accel_mps2: float = Field(1.5, ge=0.0, le=100.0)
    max_speed_mps: float = Field(3.0, gt=0.0, le=100.0)
    speed_sigma_mps: float = Field(0.25, ge=0.0, le=10.0)
    cpa_step_s: float = Field(0.1, gt=0.0, le=1.0)

    @field_validator("horizons_s")
    @classmethod
    def _horizons_valid(cls, v: list[float]) -> list[float]:
        if not v:
            raise ValueError("at least one horizon is needed")
        if any((not math.isfinite(h)) or h < 0 or h > 60 for h in v):
            raise ValueError("horizons must be finite, between 0 and 60 s")
        return sorted(set(float(h) for h in v))


class CollisionConfig(_Model):
    """Predicted centre distance below the threshold is a collision (thresholds include the robot radius)."""

    threshold_m: float = Field(0.5, gt=0.0, le=20.0)
    class_thresholds_m: dict[str, float] = Field(default_factory=dict)
    alive_threshold_m: float = Field(0.7, gt=0.0, le=20.0)

    @field_validator("class_thresholds_m")
    @classmethod
    def _thresholds_positive(cls, v: dict[str, float]) -> dict[str, float]:
        for name, t in v.items():
            if not (math.isfinite(t) and 0 < t <= 20):
                raise ValueError(f"threshold for {name!r} must be in (0, 20] m")
        return v


class TtcPolicyConfig(_Model):
    max_decel_mps2: float = Field(0.8, gt=0.0, le=20.0)
    stop_ttc_s: float = Field(1.0, ge=0.0, le=60.0)
    slow_ttc_s: float = Field(4.0, gt=0.0, le=120.0)
    min_scale: float = Field(0.2, ge=0.0, le=1.0)


class PolicyConfig(_Model):
    name: Literal["paper", "ttc", "stop_circle", "none"] = "paper"
    moving_speed_mps: float = Field(0.1, ge=0.0, le=10.0)
    clear_distance_m: float = Field(0.5, ge=0.0, le=20.0)
    stop_circle_radius_m: float = Field(1.0, gt=0.0, le=20.0)
    ttc: TtcPolicyConfig = Field(default_factory=TtcPolicyConfig)


class SupervisorConfig(_Model):
    perception_timeout_s: float = Field(0.5, gt=0.0, le=60.0)
    odom_timeout_s: float = Field(0.5, gt=0.0, le=60.0)
    cmd_timeout_s: float = Field(0.5, gt=0.0, le=60.0)
    trigger_cycles: int = Field(1, ge=1, le=100)
    release_cycles: int = Field(3, ge=1, le=1000)
    resume_hold_s: float = Field(1.0, ge=0.0, le=60.0)
    latch_faults: bool = False
    watchdog_hz: float = Field(20.0, gt=0.0, le=1000.0)


class EventLogConfig(_Model):
    path: str = "deepspatial_events.sqlite"
    queue_size: int = Field(10000, ge=10, le=10_000_000)
    snapshot_s: float = Field(5.0, gt=0.0, le=600.0)
    retention_days: float = Field(30.0, gt=0.0)
    max_size_mb: float = Field(512.0, gt=0.0)


class ApiSettings(_Model):
    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = Field(8080, ge=0, le=65535)
    token_file: Optional[str] = None
    max_body_bytes: int = Field(65536, ge=256, le=10_000_000)
    stream_hz: float = Field(5.0, gt=0.0, le=50.0)
    cors_origins: list[str] = Field(default_factory=list)
    # "process": uvicorn in a child process of its own (api/process.py), so HTTP load never holds the gate's
    # interpreter lock; "thread": in the supervisor's own process (embedding, tests)
    isolation: Literal["process", "thread"] = "process"
    nice: int = Field(10, ge=0, le=19)  # the API process's CPU priority below the gate's (isolation=process)

    @field_validator("cors_origins")
    @classmethod
    def _no_wildcard(cls, v: list[str]) -> list[str]:
        if "*" in v:
            raise ValueError("wildcard CORS origin is not allowed; list the origins")
        return v


class RosConfig(_Model):
    color_topic: str = "/camera/camera/color/image_raw"
    depth_topic: str = "/camera/camera/aligned_depth_to_color/image_raw"
    camera_info_topic: str = "/camera/camera/color/camera_info"
    odom_topic: str = "/odom"
    cmd_in_topic: str = "cmd_vel_smoothed"
    cmd_out_topic: str = "cmd_vel"
    stamped: bool = False
    odom_history_s: float = Field(2.0, gt=0.0, le=60.0)
    tokens_topic: str = "/deepspatial/tokens"
    tracks_topic: str = "/deepspatial/tracks"
    markers_topic: str = "/deepspatial/markers"
    odom_frame_id: str = "odom"
    # an image stamped after the newest odometry waits this long for odometry to catch up, then drops
    odom_wait_s: float = Field(0.1, ge=0.0, le=5.0)
    diagnostics_period_s: float = Field(1.0, gt=0.0, le=60.0)
    # the config as parameters of the node (supervisor/ros_params.py): false refuses `ros2 param set` while
    # running (anyone on the DDS domain can call it); start-up overrides (-p, --params-file) always apply
    live_parameters: bool = True


class Config(_Model):
    camera: CameraConfig = Field(default_factory=CameraConfig)
    detector: DetectorConfig = Field(default_factory=DetectorConfig)
    lexical: LexicalConfig = Field(default_factory=LexicalConfig)
    classes: ClassesConfig = Field(default_factory=ClassesConfig)
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)
    prediction: PredictionConfig = Field(default_factory=PredictionConfig)
    collision: CollisionConfig = Field(default_factory=CollisionConfig)
    policy: PolicyConfig = Field(default_factory=PolicyConfig)
    supervisor: SupervisorConfig = Field(default_factory=SupervisorConfig)
    events: EventLogConfig = Field(default_factory=EventLogConfig)
    api: ApiSettings = Field(default_factory=ApiSettings)
    ros: RosConfig = Field(default_factory=RosConfig)


def _explain(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<root>"
        parts.append(f"{key}: {e['msg']}")
    return "; ".join(parts)


def validate(data: dict[str, Any]) -> Config:
    """Build a Config from a plain dict, raising ConfigError that names every bad key."""
    try:
        return Config.model_validate(data or {})
    except ValidationError as err:
        raise ConfigError(_explain(err)) from None


def load(path: str | Path | None = None) -> Config:
    """Load a YAML file (default: config/default.yaml) into the validated model."""
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    try:
        data = yaml.safe_load(p.read_text()) if p.exists() else None
    except yaml.YAMLError as err:
        raise ConfigError(f"{p}: not valid YAML: {err}") from None
    if path is not None and not p.exists():
        raise ConfigError(f"{p}: no such config file")
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping")
    try:
        return validate(data or {})
    except ConfigError as err:
        raise ConfigError(f"{p}: {err}") from None


def flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``: the dotted keys that name a setting in messages and parameters."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        out.update(flatten(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


def unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` -> ``{"a": {"b": 1}}``: dotted keys back into a patch for ``merge``."""
    out: dict[str, Any] = {}
    for key, v in flat.items():
        *parents, leaf = key.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{key}: {p} is a value, not a section")
        node[leaf] = v
    return out


def merge(config: Config, patch: dict[str, Any]) -> Config:
    """Return a new Config with ``patch`` deep-merged in; the original is untouched (atomic update)."""

    def deep(base: dict, upd: dict) -> dict:
        out = dict(base)
        for k, v in upd.items():
            out[k] = deep(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
        return out

    if not isinstance(patch, dict):
        raise ConfigError("<root>: a config patch must be a mapping")
    return validate(deep(config.model_dump(), patch))

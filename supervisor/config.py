"""The one configuration model: YAML file, ROS parameters, CLI and REST API all validate through it.

One sub-model per concern inside ``Config``. The perception and policy sections are the parameter models
of the parts they tune (``perception.tracking.TrackerParams``, ``policies.registry.PolicyParams``, ...):
each default and bound is written once, beside the code that uses it. Every model forbids unknown keys,
so a typo is an error that names the key, at start or at PATCH, never deep inside a callback.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Literal, Optional, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from perception.classes import ClassesParams
from perception.collision import CollisionParams
from perception.detector import DetectorParams
from perception.egomotion import ODOM_HISTORY_S, CameraExtrinsic
from perception.lexical import DepthRange, LexicalConfig
from perception.params import explain
from perception.prediction import PredictionParams
from perception.tracking import TrackerParams
from policies.registry import PolicyParams

# the repository's config/ through the link supervisor/share, so the wheel carries it (default.yaml, fastdds.xml,
# the params file, the launch file and the service unit) and an installed copy finds it beside this module
CONFIG_DIR = Path(__file__).resolve().parent / "share"
DEFAULT_CONFIG_PATH = CONFIG_DIR / "default.yaml"
#: Fast DDS profile with a 16 MB shared-memory segment (SPEC 8), used unless FASTRTPS_DEFAULT_PROFILES_FILE is set
FASTDDS_PROFILE = CONFIG_DIR / "fastdds.xml"


class _Model(BaseModel):
    # NaN / inf are never a setting: refused in every field (a NaN camera offset would pass every bound)
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class ConfigError(ValueError):
    """A configuration value was rejected; the message names the key and the reason."""


class ConfigRefused(ConfigError):
    """A valid change refused while running (restart-only, or weakening supervision): PATCH answers 409."""

    def __init__(self, message: str, keys: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.keys = keys


class CameraConfig(CameraExtrinsic, DepthRange):
    """Camera mounting (camera body -> robot base), its usable depth range, and colour/depth pairing."""

    sync_slop_s: float = Field(0.02, ge=0.0, le=1.0)
    # metres per count of a 16UC1/mono16 depth image (RealSense, OAK-D, Azure Kinect, Orbbec: 0.001); 32FC1 is metres
    depth_unit_m: float = Field(0.001, gt=0.0, le=1.0)


class CameraEntry(CameraConfig):
    """One camera of the ``cameras:`` section (keyed by its name): its three topics and all ``camera:`` holds."""

    color_topic: str = "camera/camera/color/image_raw"
    depth_topic: str = "camera/camera/aligned_depth_to_color/image_raw"
    camera_info_topic: str = "camera/camera/color/camera_info"


class CameraSource(CameraEntry):
    """A camera with its name: what ``Config.camera_sources()`` gives, one per camera."""

    name: str = "front"


class SupervisorConfig(_Model):
    perception_timeout_s: float = Field(0.5, gt=0.0, le=60.0)
    odom_timeout_s: float = Field(0.5, gt=0.0, le=60.0)
    cmd_timeout_s: float = Field(0.5, gt=0.0, le=60.0)
    trigger_cycles: int = Field(1, ge=1, le=100)
    # and the run of stop decisions has lasted this long since the last frame that did not decide stop, so
    # the debounce does not shrink with the camera rate: one frame at 15 Hz, two at 30 Hz
    trigger_min_s: float = Field(0.05, ge=0.0, le=5.0)
    release_cycles: int = Field(3, ge=1, le=1000)
    resume_hold_s: float = Field(1.0, ge=0.0, le=60.0)
    latch_faults: bool = False
    watchdog_hz: float = Field(20.0, gt=0.0, le=1000.0)
    # Nav2's collision monitor's meaning: zeros for this long after the last command, then silence until the
    # next one, so another velocity source can drive the base while navigation is idle
    stop_pub_timeout_s: float = Field(2.0, ge=0.0, le=3600.0)


class EventLogConfig(_Model):
    path: str = "deepspatial_events.sqlite"
    queue_size: int = Field(10000, ge=10, le=10_000_000)
    snapshot_s: float = Field(5.0, gt=0.0, le=600.0)
    # floors: a tiny value would let one change wipe the log, the config-change event among it
    retention_days: float = Field(30.0, ge=1.0, le=36500.0)
    max_size_mb: float = Field(512.0, ge=16.0, le=1_000_000.0)


class RecordingConfig(_Model):
    """The episode recorder (supervisor/recording/): what it keeps, how much, and where it writes."""

    enabled: bool = True
    # recordings' folder; None = "<event log stem>_recordings" beside the event log
    dir: Optional[str] = None
    before_s: float = Field(10.0, ge=0.0, le=120.0)  # N: the ring buffer's depth before an episode opens
    after_s: float = Field(5.0, ge=0.0, le=120.0)    # M: how long after it opens the recording goes on
    frame_hz: float = Field(2.0, gt=0.0, le=30.0)    # colour frames kept per second
    frame_width_px: int = Field(320, ge=16, le=1920)  # frames are downscaled to this width (never up)
    jpeg_quality: int = Field(75, ge=10, le=95)
    quota_mb: float = Field(1024.0, ge=16.0, le=10_000_000.0)  # all recordings together; the oldest go first
    queue_size: int = Field(16, ge=1, le=100)        # recordings waiting for the writer; more are dropped
    buffer_mb: float = Field(64.0, gt=0.0, le=4096.0)  # raw frames held in the ring buffer; more are dropped
    # "process": under ``deepspatial run``, a child process of its own subscribes every camera's colour topic,
    # keeps the frames and encodes and writes the recordings (supervisor/recording/process.py), so none of it
    # holds the gate's interpreter lock; "thread": all of it in the gate's process (embedding)
    isolation: Literal["process", "thread"] = "process"
    nice: int = Field(10, ge=0, le=19)  # the recorder process's CPU priority below the gate's
    # Linux SCHED_IDLE for the recorder process: it runs on CPU time nothing else wants, and a waking gate,
    # perception or Nav2 thread takes its core at once (a niced process keeps it for the rest of its slice,
    # up to a few ms); on a machine with no spare CPU it runs last and its recordings may lack frames
    idle_priority: bool = True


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


class FleetConfig(_Model):
    """Shipping this robot's closed events and recordings to the fleet (fleet/, ``deepspatial events ship``),
    from a process of its own inside ``deepspatial run``; off unless ``enabled``."""

    enabled: bool = False
    db: Optional[str] = None          # postgresql://user@host/db (password: PGPASSWORD or ~/.pgpass)
    recordings: Optional[str] = None  # s3://bucket/prefix (AWS_* environment) or file:///dir
    robot: Optional[str] = Field(None, pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,62}$")  # its key in the fleet
    batch_rows: int = Field(200, ge=1, le=10000)      # rows per transaction (and all the shipper holds)
    poll_s: float = Field(2.0, gt=0.0, le=3600.0)     # how often it looks for newly closed events
    max_backoff_s: float = Field(30.0, gt=0.0, le=3600.0)  # retries of a database or store that is down
    max_recording_mb: float = Field(256.0, gt=0.0)    # a larger recording is skipped, its row says so
    recording_wait_s: float = Field(60.0, ge=0.0, le=3600.0)  # how long a closed row waits for its recording
    nice: int = Field(10, ge=0, le=19)

    @model_validator(mode="after")
    def _complete(self) -> "FleetConfig":
        if self.enabled and not (self.db and self.recordings and self.robot):
            raise ValueError("fleet.enabled needs fleet.db, fleet.recordings and fleet.robot")
        return self


class RobotConfig(_Model):
    """The robot's footprint in base_link: a circle of ``radius_m`` about its centre, or ``polygon`` (x, y
    corners in order, metres) when given. The simulator's base has this radius (sim/world/world.py)."""

    radius_m: float = Field(0.3, gt=0.0, le=5.0)
    polygon: Optional[list[tuple[float, float]]] = Field(None, min_length=3, max_length=32)

    @field_validator("polygon")
    @classmethod
    def _a_real_polygon(cls, v: Optional[list[tuple[float, float]]]) -> Optional[list[tuple[float, float]]]:
        if v is None:
            return v
        area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(v, v[1:] + v[:1]))
        if abs(area2) < 1e-6 or max(abs(c) for p in v for c in p) > 5.0:
            raise ValueError("the polygon must enclose an area, its corners within 5 m of base_link")
        return v


class CoverageConfig(_Model):
    """Where no camera sees (supervisor/coverage.py): a command whose footprint sweep over ``horizon_s``
    enters ground no camera saw within ``max_age_s`` is slowed (to ``unseen_speed_mps`` at the footprint's
    fastest point), stopped, or allowed (only logged)."""

    horizon_s: float = Field(1.0, gt=0.0, le=10.0)
    # one second: 15-30 frames of every camera, twice the perception timeout (a longer gap faults anyway),
    # and a walking person (1.4 m/s) crosses 1.4 m in it: older ground is no evidence it is still clear
    max_age_s: float = Field(1.0, gt=0.0, le=10.0)
    unseen: Literal["slow", "stop", "allow"] = "slow"
    unseen_speed_mps: float = Field(0.1, ge=0.0, le=2.0)
    # the blind ring beside and below a camera: ground this near the footprint in front of a camera counts as seen
    near_m: float = Field(0.3, ge=0.0, le=2.0)
    # ground a camera, turning and moving with the robot on the command's arc, has in view this long before the
    # footprint reaches it counts as seen (the check runs again on every command); >= horizon_s: never
    lead_s: float = Field(0.5, ge=0.0, le=10.0)


class RosConfig(_Model):
    # relative names: `--ros-args -r __ns:=/robot1` moves every topic the nodes own (`/diagnostics` stays
    # absolute, as the ROS convention wants); without a namespace they resolve to /odom, /deepspatial/... as before
    color_topic: str = "camera/camera/color/image_raw"
    depth_topic: str = "camera/camera/aligned_depth_to_color/image_raw"
    camera_info_topic: str = "camera/camera/color/camera_info"
    odom_topic: str = "odom"
    cmd_in_topic: str = "cmd_vel_smoothed"
    cmd_out_topic: str = "cmd_vel"
    # Twist (false) or TwistStamped (true) on each side, independently (Nav2 sends Twist unless
    # enable_stamped_cmd_vel; Jazzy's diff_drive_controller takes TwistStamped); a stamped output of an
    # unstamped input carries the node clock's stamp and base_frame_id
    cmd_in_stamped: bool = False
    cmd_out_stamped: bool = False
    base_frame_id: str = "base_link"
    # an input (image, tracks, odometry) stamped further ahead of the node clock than this is not fresh
    max_future_stamp_s: float = Field(0.2, ge=0.0, le=60.0)
    odom_history_s: float = Field(ODOM_HISTORY_S, gt=0.0, le=60.0)
    tokens_topic: str = "deepspatial/tokens"
    tracks_topic: str = "deepspatial/tracks"
    markers_topic: str = "deepspatial/markers"
    odom_frame_id: str = "odom"
    # an image stamped after the newest odometry waits this long for odometry to catch up, then drops
    odom_wait_s: float = Field(0.1, ge=0.0, le=5.0)
    diagnostics_period_s: float = Field(1.0, gt=0.0, le=60.0)
    # the config as parameters of the node (supervisor/ros/ros_params.py): false refuses `ros2 param set` while
    # running (anyone on the DDS domain can call it); start-up overrides (-p, --params-file) always apply
    live_parameters: bool = False


class Config(_Model):
    camera: CameraConfig = Field(default_factory=CameraConfig)
    # several cameras, by name (as Nav2's collision monitor names its sources), each with its topics and mount;
    # empty: the one camera is ``camera:`` on the ``ros.*_topic`` topics (``camera_sources()`` gives them either way)
    cameras: dict[str, CameraEntry] = Field(default_factory=dict, max_length=8)
    detector: DetectorParams = Field(default_factory=DetectorParams)
    lexical: LexicalConfig = Field(default_factory=LexicalConfig)
    classes: ClassesParams = Field(default_factory=ClassesParams)
    tracker: TrackerParams = Field(default_factory=TrackerParams)
    prediction: PredictionParams = Field(default_factory=PredictionParams)
    collision: CollisionParams = Field(default_factory=CollisionParams)
    policy: PolicyParams = Field(default_factory=PolicyParams)
    supervisor: SupervisorConfig = Field(default_factory=SupervisorConfig)
    events: EventLogConfig = Field(default_factory=EventLogConfig)
    recording: RecordingConfig = Field(default_factory=RecordingConfig)
    api: ApiSettings = Field(default_factory=ApiSettings)
    ros: RosConfig = Field(default_factory=RosConfig)
    fleet: FleetConfig = Field(default_factory=FleetConfig)
    robot: RobotConfig = Field(default_factory=RobotConfig)
    coverage: CoverageConfig = Field(default_factory=CoverageConfig)

    @model_validator(mode="after")
    def _one_way_to_name_cameras(self) -> "Config":
        if not self.cameras:
            return self
        for name in self.cameras:
            if not _CAMERA_NAME.fullmatch(name):
                raise ValueError(f"cameras.{name}: a camera's name is a letter then letters, digits or _ (32 at most)")
        topics = [t for c in self.cameras.values() for t in (c.color_topic, c.depth_topic, c.camera_info_topic)]
        if len(set(topics)) != len(topics):
            raise ValueError("cameras: two cameras share a topic; give each its own color, depth and info topics")
        # a value other than the default (merge() dumps every field, so "set" alone would refuse every patch)
        camera, ros = CameraConfig(), RosConfig()
        given = [f"camera.{k}" for k in sorted(self.camera.model_fields_set)
                 if getattr(self.camera, k) != getattr(camera, k)] + \
                [f"ros.{k}" for k in sorted(self.ros.model_fields_set & set(_CAMERA_TOPICS))
                 if getattr(self.ros, k) != getattr(ros, k)]
        if given:
            raise ValueError(f"cameras: given with {', '.join(given)}; put those in each camera's entry")
        return self

    def camera_sources(self) -> tuple[CameraSource, ...]:
        """Every camera, named, with its topics and mount: the ``cameras:`` list, or the one camera."""
        if self.cameras:
            return tuple(CameraSource(name=name, **c.model_dump()) for name, c in self.cameras.items())
        topics = {k: getattr(self.ros, k) for k in _CAMERA_TOPICS}
        return (CameraSource(name="front", **self.camera.model_dump(), **topics),)


_CAMERA_TOPICS = ("color_topic", "depth_topic", "camera_info_topic")
_CAMERA_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,31}")


def validate(data: dict[str, Any]) -> Config:
    """Build a Config from a plain dict, raising ConfigError that names every bad key."""
    try:
        return Config.model_validate(data or {})
    except ValidationError as err:
        raise ConfigError(explain(err)) from None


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


# ---- run-time changes: the metadata of every setting, in this one place ----------------------------------------
# Read by SupervisorService.apply_config / LiveConfig (supervisor/live_config.py), by the ROS parameters'
# descriptors (read_only) and by the README's table (``liveness_table``). A live setting is named one by one
# and says which direction keeps supervision at least as strong; a restart-only one may be a whole section.


@dataclass(frozen=True)
class Liveness:
    """How a setting takes a change while the supervisor runs."""

    live: bool                        # applied live with an observable effect; False: refused, needs a restart
    safer: Optional[str] = None       # "lower" / "higher": the direction that never weakens supervision
    weakening: tuple[Any, ...] = ()   # or: the values that weaken it (policy.kind none, closest_approach off)
    order: tuple[Any, ...] = ()       # or: the values from weakest to strongest (coverage.unseen)

    @property
    def tunable(self) -> bool:
        """May change at run time (REST or ROS), in the safe direction."""
        return self.live

    def weakens(self, old: Any, new: Any) -> bool:
        if new in self.weakening and old not in self.weakening:
            return True
        if self.order:
            return self.order.index(new) < self.order.index(old)
        if self.safer == "lower":
            return new > old
        return self.safer == "higher" and new < old


RESTART = Liveness(live=False)
LOWER_IS_SAFER = Liveness(live=True, safer="lower")    # a timeout, a debounce: longer weakens
HIGHER_IS_SAFER = Liveness(live=True, safer="higher")  # a threshold, a distance, a hold, a retention: less weakens

#: dotted key (or a whole section) -> how a change while running is taken; the longest match wins.
LIVENESS: dict[str, Liveness] = {
    # built once at start (camera mount, detector session, lexical, classes, tracker, predictor, API, topics)
    "camera": RESTART, "cameras": RESTART, "detector": RESTART, "lexical": RESTART, "classes": RESTART, "tracker": RESTART,
    "prediction": RESTART, "api": RESTART, "ros": RESTART, "fleet": RESTART,
    "collision.threshold_m": HIGHER_IS_SAFER,
    "collision.alive_threshold_m": HIGHER_IS_SAFER,
    "collision.class_thresholds_m": RESTART,   # a removed class falls back to another threshold: no one direction
    "collision.cpa_step_s": LOWER_IS_SAFER,     # a finer closest-approach grid
    "policy.kind": Liveness(live=True, weakening=("none",)),
    "policy.paper.moving_speed_mps": RESTART,  # rule 2 reads it both ways: no safe direction
    "policy.paper.clear_distance_m": HIGHER_IS_SAFER,
    "policy.paper.closest_approach": Liveness(live=True, weakening=(False,)),
    "policy.paper.still_horizon_s": HIGHER_IS_SAFER,  # a shorter look ahead at still objects stops later
    "policy.stop_circle.radius_m": HIGHER_IS_SAFER,
    "policy.ttc.max_decel_mps2": LOWER_IS_SAFER,
    "policy.ttc.stop_ttc_s": HIGHER_IS_SAFER,
    "policy.ttc.slow_ttc_s": HIGHER_IS_SAFER,
    "policy.ttc.min_scale": LOWER_IS_SAFER,
    "supervisor.perception_timeout_s": LOWER_IS_SAFER,
    "supervisor.odom_timeout_s": LOWER_IS_SAFER,
    "supervisor.cmd_timeout_s": LOWER_IS_SAFER,
    "supervisor.trigger_cycles": LOWER_IS_SAFER,
    "supervisor.trigger_min_s": LOWER_IS_SAFER,
    "supervisor.release_cycles": HIGHER_IS_SAFER,
    "supervisor.resume_hold_s": HIGHER_IS_SAFER,
    "supervisor.latch_faults": Liveness(live=True, weakening=(False,)),
    "supervisor.watchdog_hz": RESTART,         # the node's timer is made at start
    "supervisor.stop_pub_timeout_s": HIGHER_IS_SAFER,   # read each watchdog tick; shorter: zeros held less long
    "events.path": RESTART, "events.queue_size": RESTART,
    "events.snapshot_s": HIGHER_IS_SAFER,
    "events.retention_days": HIGHER_IS_SAFER,
    "events.max_size_mb": HIGHER_IS_SAFER,
    "recording.enabled": RESTART, "recording.dir": RESTART,
    "recording.before_s": HIGHER_IS_SAFER, "recording.after_s": HIGHER_IS_SAFER,
    "recording.frame_hz": HIGHER_IS_SAFER, "recording.frame_width_px": HIGHER_IS_SAFER,
    "recording.jpeg_quality": HIGHER_IS_SAFER, "recording.quota_mb": HIGHER_IS_SAFER,
    "recording.queue_size": HIGHER_IS_SAFER, "recording.buffer_mb": HIGHER_IS_SAFER,
    "recording.isolation": RESTART, "recording.nice": RESTART,
    "recording.idle_priority": RESTART,
    "robot": RESTART,                          # a footprint has no one safe direction (a polygon)
    "coverage.horizon_s": HIGHER_IS_SAFER,     # a longer look ahead checks more ground
    "coverage.max_age_s": LOWER_IS_SAFER,      # older views count as seen: weaker
    "coverage.unseen": Liveness(live=True, order=("allow", "slow", "stop")),
    "coverage.unseen_speed_mps": LOWER_IS_SAFER,
    "coverage.near_m": LOWER_IS_SAFER,
    "coverage.lead_s": HIGHER_IS_SAFER,         # a shorter lead credits more of what a camera will see
}


def setting_keys(model: type[BaseModel] = Config, prefix: str = "") -> Iterator[str]:
    """Every leaf setting of the model, as its dotted key, in the model's order (sections walked, not values)."""
    for name, field in model.model_fields.items():
        sub = field.annotation
        if isinstance(sub, type) and issubclass(sub, BaseModel):
            yield from setting_keys(sub, f"{prefix}{name}.")
        else:
            yield f"{prefix}{name}"


def liveness(key: str) -> Liveness:
    """The metadata of ``key`` (a leaf, or a key inside a mapping setting); KeyError when none is written."""
    parts = key.split(".")
    for n in range(len(parts), 0, -1):
        found = LIVENESS.get(".".join(parts[:n]))
        if found is not None:
            return found
    raise KeyError(f"{key}: no liveness metadata in supervisor/config.py LIVENESS")


def field_of(key: str):
    """The pydantic ``FieldInfo`` of a leaf setting (``supervisor.cmd_timeout_s``, ``cameras.rear.color_topic``)."""
    model: Any = Config
    *sections, leaf = key.split(".")
    for name in sections:
        # in a mapping section (``cameras``) the key is an entry's name: the entry's model goes on
        model = get_args(model)[1] if get_origin(model) is dict else model.model_fields[name].annotation
    return model.model_fields[leaf]


def bounds(key: str) -> tuple[Optional[float], Optional[float]]:
    """The (lower, upper) bounds the model puts on a numeric setting (None where it has none)."""
    lo = hi = None
    for m in field_of(key).metadata:   # annotated_types' Ge / Gt / Le / Lt, one per bound
        lo = next((v for v in (getattr(m, "ge", None), getattr(m, "gt", None)) if v is not None), lo)
        hi = next((v for v in (getattr(m, "le", None), getattr(m, "lt", None)) if v is not None), hi)
    return lo, hi


def _describe(meta: Liveness) -> tuple[str, str]:
    if not meta.live:
        return "restart", ""
    if meta.weakening:
        return "live", "to " + " or ".join(f"`{yaml.safe_dump(v).splitlines()[0]}`" for v in meta.weakening)
    if meta.order:
        return "live", "to a weaker of `" + "` < `".join(meta.order) + "`"
    return "live", "larger" if meta.safer == "lower" else "smaller"


def liveness_table() -> str:
    """The README's table of every setting: applied live or at a restart, and which live change is refused."""
    rows = ["| setting | while running | refused as weakening |", "|---|---|---|"]
    for entry, meta in LIVENESS.items():
        applied, weak = _describe(meta)
        rows.append(f"| `{entry}{'.*' if entry in Config.model_fields else ''}` | {applied} | {weak} |")
    return "\n".join(rows) + "\n"

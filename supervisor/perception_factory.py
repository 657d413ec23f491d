"""The validated config -> the perception chain it describes: the one place that builds perception from it.

The config's perception sections are perception's own parameter models, so this only picks them out and
joins the camera to the odometry history; perception never imports the supervisor.
"""
from __future__ import annotations

from typing import Callable, Optional

from perception.egomotion import Egomotion
from perception.frame_processor import Camera, FrameDetector, FrameProcessor
from perception.lexical import LexicalParams
from perception.pipeline import Pipeline, PipelineParams
from supervisor.config import CameraConfig, Config


def pipeline_params(cfg: Config) -> PipelineParams:
    """The tracker, prediction, collision and classes sections of ``cfg``, as one ``PipelineParams``."""
    return PipelineParams(tracker=cfg.tracker, prediction=cfg.prediction, collision=cfg.collision,
                          classes=cfg.classes)


def build_pipeline(cfg: Config, ids: Optional[Callable[[], int]] = None) -> Pipeline:
    """The tokens -> tracks -> forecasts chain as configured (``detector.max_rate_hz``: which frames coast)."""
    return Pipeline.build(pipeline_params(cfg), ids=ids, max_detect_hz=cfg.detector.max_rate_hz)


def follow_config(service, pipeline: Pipeline) -> None:
    """Make ``pipeline`` follow live config changes of ``service`` (PATCH /api/v1/config, a parameter set);
    ``service`` is a SupervisorService or a supervisor.live_config.LiveConfig.

    The collision thresholds are rebuilt into a new forecaster, swapped atomically with the service's own
    change; the tracker keeps its tracks. ``tracker.*`` and ``prediction.*`` are restart-only
    (``supervisor.config.LIVENESS``): the service refuses them before this is asked.
    """
    def prepare(new: Config):
        old = service.config()
        if new.prediction == old.prediction and new.collision == old.collision:
            return None
        forecaster = pipeline_params(new).make_forecaster()
        return lambda: pipeline.set_forecaster(forecaster)

    service.add_config_listener(prepare)


def lexical_params(cfg: Config, camera: Optional[CameraConfig] = None) -> LexicalParams:
    """Box -> 3D point parameters: ``cfg.lexical`` plus the camera's depth range and depth unit (RGB in);
    ``camera`` default: the first of ``cfg.camera_sources()``."""
    camera = camera if camera is not None else cfg.camera_sources()[0]
    return LexicalParams.of(cfg.lexical, camera, depth_unit_m=camera.depth_unit_m)


def build_cameras(cfg: Config) -> tuple[Camera, ...]:
    """Every camera of ``cfg.camera_sources()`` as the processor takes it: name, mount, lexical parameters."""
    return tuple(Camera(src.name, src, lexical_params(cfg, src)) for src in cfg.camera_sources())


def build_egomotion(cfg: Config) -> Egomotion:
    """The one odometry history (``ros.odom_history_s``) every camera's frames are placed through; its
    extrinsic is the first camera's mounting."""
    return Egomotion(cfg.camera_sources()[0], history_s=cfg.ros.odom_history_s)


def build_frame_processor(cfg: Config, detector: FrameDetector,
                          ids: Optional[Callable[[], int]] = None) -> FrameProcessor:
    """Detector + lexical + egomotion + pipeline for one synchronised frame of any camera, as configured."""
    cameras = build_cameras(cfg)
    return FrameProcessor(detector, build_egomotion(cfg), build_pipeline(cfg, ids), cameras[0].lexical,
                          cameras=cameras)

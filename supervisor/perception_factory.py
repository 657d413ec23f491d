"""The validated config -> the perception chain it describes: the one place that builds perception from it.

The config's perception sections are perception's own parameter models, so this only picks them out and
joins the camera to the odometry history; perception never imports the supervisor.
"""
from __future__ import annotations

from typing import Callable, Optional

from perception.egomotion import Egomotion
from perception.frame_processor import FrameDetector, FrameProcessor
from perception.lexical import LexicalParams
from perception.pipeline import Pipeline, PipelineParams
from supervisor.config import Config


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


def lexical_params(cfg: Config) -> LexicalParams:
    """Box -> 3D point parameters: ``cfg.lexical`` plus the camera's depth range and depth unit (RGB in)."""
    return LexicalParams.of(cfg.lexical, cfg.camera, depth_unit_m=cfg.camera.depth_unit_m)


def build_egomotion(cfg: Config) -> Egomotion:
    """The odometry history (``ros.odom_history_s``) with the camera mounting of ``cfg.camera``."""
    return Egomotion(cfg.camera, history_s=cfg.ros.odom_history_s)


def build_frame_processor(cfg: Config, detector: FrameDetector,
                          ids: Optional[Callable[[], int]] = None) -> FrameProcessor:
    """Detector + lexical + egomotion + pipeline for one synchronised frame, as configured."""
    return FrameProcessor(detector, build_egomotion(cfg), build_pipeline(cfg, ids), lexical_params(cfg))

"""The validated config -> perception's plain parameters: the one adapter, so perception never imports us."""
from __future__ import annotations

from typing import Callable, Optional

from perception.collision import CollisionParams
from perception.egomotion import CameraExtrinsic, Egomotion
from perception.frame_processor import FrameDetector, FrameProcessor
from perception.lexical import LexicalParams
from perception.pipeline import Pipeline, PipelineParams
from perception.prediction import PredictorParams
from perception.tracking import KalmanParams
from perception.tracking_paper import PaperParams
from supervisor.config import Config


def pipeline_params(cfg: Config) -> PipelineParams:
    """Every perception parameter of ``cfg`` (tracker, prediction, collision, classes) as plain values."""
    t, pr, c = cfg.tracker, cfg.prediction, cfg.collision
    return PipelineParams(
        tracker_kind=t.kind,
        kalman=KalmanParams(**t.kalman.model_dump()),
        paper=PaperParams(**t.paper.model_dump()),
        predictor_kind=pr.kind,
        predictor=PredictorParams(
            accel_time_constant_s=pr.accel_time_constant_s, velocity_time_constant_s=pr.velocity_time_constant_s,
            max_accel_mps2=pr.max_accel_mps2, max_speed_mps=pr.max_speed_mps, speed_sigma_mps=pr.speed_sigma_mps,
        ),
        horizons_s=tuple(pr.horizons_s),
        collision=CollisionParams(threshold_m=c.threshold_m, alive_threshold_m=c.alive_threshold_m,
                                  class_thresholds_m=dict(c.class_thresholds_m), cpa_step_s=pr.cpa_step_s),
        dynamic_classes=tuple(cfg.classes.dynamic),
        alive_classes=tuple(cfg.classes.alive),
    )


def build_pipeline(cfg: Config, ids: Optional[Callable[[], int]] = None) -> Pipeline:
    """The tokens -> tracks -> forecasts chain as configured."""
    return Pipeline.build(pipeline_params(cfg), ids=ids)


def follow_config(service, pipeline: Pipeline) -> None:
    """Make ``pipeline`` follow live config changes of ``service`` (PATCH /api/v1/config, a parameter set);
    ``service`` is a SupervisorService or a supervisor.live_config.LiveConfig.

    Horizons, the predictor and the collision thresholds are rebuilt and swapped atomically with the
    service's own change; the tracker keeps its tracks (changing ``tracker.*`` takes effect at restart).
    """
    def prepare(new: Config):
        old_params, new_params = pipeline_params(service.config()), pipeline_params(new)
        keys = ("predictor_kind", "predictor", "horizons_s", "collision")
        if all(getattr(old_params, k) == getattr(new_params, k) for k in keys):
            return None
        forecaster = Pipeline.build(new_params).forecaster
        return lambda: pipeline.set_forecaster(forecaster)

    service.add_config_listener(prepare)


def lexical_params(cfg: Config) -> LexicalParams:
    """Box -> 3D point parameters: ``cfg.lexical`` plus the camera's depth range (RGB in, millimetre depth)."""
    lx, cam = cfg.lexical, cfg.camera
    return LexicalParams(crop_fraction=lx.crop_fraction, estimator=lx.estimator,
                         min_valid_points=lx.min_valid_points, hist_bins=lx.hist_bins,
                         min_range_m=cam.min_range_m, max_range_m=cam.max_range_m)


def build_egomotion(cfg: Config) -> Egomotion:
    """The odometry history (``ros.odom_history_s``) with the camera mounting of ``cfg.camera``."""
    extrinsic = CameraExtrinsic(tuple(cfg.camera.translation_m), tuple(cfg.camera.rpy_rad))
    return Egomotion(extrinsic, history_s=cfg.ros.odom_history_s)


def build_frame_processor(cfg: Config, detector: FrameDetector,
                          ids: Optional[Callable[[], int]] = None) -> FrameProcessor:
    """Detector + lexical + egomotion + pipeline for one synchronised frame, as configured."""
    return FrameProcessor(detector, build_egomotion(cfg), build_pipeline(cfg, ids), lexical_params(cfg))

"""The validated config -> perception's plain parameters: the one adapter, so perception never imports us."""
from __future__ import annotations

from typing import Callable, Optional

from perception.collision import CollisionParams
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

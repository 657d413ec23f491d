"""One frame through the one-way chain: tokens -> tracks -> forecasts (SPEC 2), with per-stage timings.

The detector + lexical front end sits in front of ``Pipeline.step`` (it produces the odom-frame tokens)
and can be swapped without touching this; the tracker and predictor are chosen by name from their
registries. Built from plain parameters (``PipelineParams``); ``supervisor.perception_factory`` turns
the validated config into them, so perception never imports the supervisor.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

from perception.classes import TABLE_I_ALIVE, TABLE_I_DYNAMIC, ClassTable
from perception.collision import CollisionParams, Forecaster
from perception.prediction import PredictorParams, make_predictor
from perception.tracking import KalmanParams, make_tracker
from perception.tracking_paper import PaperParams
from perception.types import Frame, RobotState, Token


@dataclass(frozen=True)
class PipelineParams:
    """Everything the perception chain needs, as plain values."""

    tracker_kind: str = "kalman"
    kalman: KalmanParams = field(default_factory=KalmanParams)
    paper: PaperParams = field(default_factory=PaperParams)
    predictor_kind: str = "damped"
    predictor: PredictorParams = field(default_factory=PredictorParams)
    horizons_s: tuple[float, ...] = (1.0, 3.0, 5.0)
    collision: CollisionParams = field(default_factory=CollisionParams)
    dynamic_classes: tuple[str, ...] = TABLE_I_DYNAMIC
    alive_classes: tuple[str, ...] = TABLE_I_ALIVE

    def class_table(self) -> ClassTable:
        return ClassTable(self.dynamic_classes, self.alive_classes)

    def make_tracker(self, ids: Optional[Callable[[], int]] = None, kind: Optional[str] = None):
        kind = kind or self.tracker_kind
        return make_tracker(kind, self.kalman if kind == "kalman" else self.paper, self.class_table(), ids)

    def make_predictor(self, kind: Optional[str] = None):
        return make_predictor(kind or self.predictor_kind, self.predictor)


class Pipeline:
    """``step(tokens, stamp_s, robot) -> Frame``; ``reset()`` on an odometry jump or a clock going back."""

    def __init__(self, tracker, forecaster: Forecaster, clock: Callable[[], float] = time.perf_counter) -> None:
        self.tracker = tracker
        self.forecaster = forecaster
        self._clock = clock

    @classmethod
    def build(cls, params: PipelineParams = PipelineParams(), ids: Optional[Callable[[], int]] = None,
              clock: Callable[[], float] = time.perf_counter) -> "Pipeline":
        forecaster = Forecaster(params.make_predictor(), params.horizons_s, params.collision)
        return cls(params.make_tracker(ids), forecaster, clock)

    def reset(self) -> None:
        self.tracker.reset()

    def set_forecaster(self, forecaster: Forecaster) -> None:
        """Swap horizons, predictor or collision thresholds live; the next ``step`` uses the new one."""
        self.forecaster = forecaster  # one attribute store: a step in flight keeps the one it read

    def step(self, tokens: Sequence[Token], stamp_s: float, robot: RobotState) -> Frame:
        t0 = self._clock()
        tracks = self.tracker.update(tokens, stamp_s)
        t1 = self._clock()
        forecasts = self.forecaster.forecast(tracks, robot, stamp_s)
        t2 = self._clock()
        return Frame(stamp_s=stamp_s, tokens=tuple(tokens), tracks=tuple(tracks), forecasts=tuple(forecasts),
                     robot=robot, timings_ms={"tracking": (t1 - t0) * 1e3, "prediction": (t2 - t1) * 1e3,
                                              "total": (t2 - t0) * 1e3})

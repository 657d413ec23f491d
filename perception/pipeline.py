"""One frame through the one-way chain: tokens -> tracks -> forecasts (SPEC 2), with per-stage timings.

The detector + lexical front end sits in front of ``Pipeline.step`` (it produces the odom-frame tokens)
and can be swapped without touching this; the tracker and predictor are chosen by name from their
registries. Built from ``PipelineParams``: the config's ``tracker``, ``prediction``, ``collision`` and
``classes`` sections are these same models, so perception never imports the supervisor.
"""
from __future__ import annotations

import time
from typing import Callable, Optional, Sequence

from pydantic import Field

from perception.classes import ClassesParams, ClassTable
from perception.collision import CollisionParams, Forecaster
from perception.params import Params
from perception.prediction import PredictionParams, make_predictor
from perception.tracking import TrackerParams, make_tracker
from perception.types import Frame, RobotState, Token


class PipelineParams(Params):
    """Everything the tokens -> tracks -> forecasts chain needs: the config's sections of the same names."""

    tracker: TrackerParams = Field(default_factory=TrackerParams)
    prediction: PredictionParams = Field(default_factory=PredictionParams)
    collision: CollisionParams = Field(default_factory=CollisionParams)
    classes: ClassesParams = Field(default_factory=ClassesParams)

    def class_table(self) -> ClassTable:
        return self.classes.table()

    def make_tracker(self, ids: Optional[Callable[[], int]] = None, kind: Optional[str] = None):
        return make_tracker(kind, self.tracker, self.class_table(), ids)

    def make_predictor(self, kind: Optional[str] = None):
        return make_predictor(kind, self.prediction)

    def make_forecaster(self) -> Forecaster:
        p = self.prediction
        return Forecaster(self.make_predictor(), p.horizons_s, self.collision, p.cpa_step_s)


class Pipeline:
    """``step(tokens, stamp_s, robot) -> Frame``; ``reset()`` on an odometry jump or a clock going back."""

    def __init__(self, tracker, forecaster: Forecaster, clock: Callable[[], float] = time.perf_counter) -> None:
        self.tracker = tracker
        self.forecaster = forecaster
        self._clock = clock

    @classmethod
    def build(cls, params: PipelineParams = PipelineParams(), ids: Optional[Callable[[], int]] = None,
              clock: Callable[[], float] = time.perf_counter) -> "Pipeline":
        return cls(params.make_tracker(ids), params.make_forecaster(), clock)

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

"""One frame through the one-way chain: tokens -> tracks -> forecasts (SPEC 2), with per-stage timings.

The detector + lexical front end sits in front of ``Pipeline.step`` (it produces the odom-frame tokens)
and can be swapped without touching this; the tracker and predictor are chosen by name from their
registries. Built from ``PipelineParams``: the config's ``tracker``, ``prediction``, ``collision`` and
``classes`` sections are these same models, so perception never imports the supervisor.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable, Optional, Sequence

from pydantic import Field

from perception.classes import ClassesParams, ClassTable
from perception.collision import CollisionParams, Forecaster
from perception.detection_rate import DetectionRate
from perception.params import Params
from perception.prediction import PredictionParams, make_predictor
from perception.tracking import TrackerParams, make_tracker
from perception.types import Frame, RobotState, Token, Track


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
        """Under the ``paper`` tracker every dynamic object is forecast, one without a speed yet (tentative:
        unmatched) at its present position (eq. 9 with zero speed): the papers predict "all future positions
        of the dynamic objects". The Kalman tracker's tentative tracks are not forecast (unconfirmed noise)."""
        p = self.prediction
        return Forecaster(self.make_predictor(), p.horizons_s, self.collision, self.collision.cpa_step_s,
                          include_tentative=self.tracker.kind == "paper")


def coasted(track: Track, dt_s: float) -> Track:
    """``track`` moved ``dt_s`` on at its velocity; its measurement stamp and counters stay as they were."""
    x, y = track.position
    vx, vy = track.velocity
    return dataclasses.replace(track, position=(x + vx * dt_s, y + vy * dt_s), age_s=track.age_s + dt_s)


class Pipeline:
    """``step(tokens, stamp_s, robot) -> Frame``; ``coast(stamp_s, robot)`` for a frame the detector skips
    (``detect_due`` says which, for ``max_detect_hz``); ``reset()`` on an odometry jump or a clock going back."""

    def __init__(self, tracker, forecaster: Forecaster, clock: Callable[[], float] = time.perf_counter,
                 max_detect_hz: float = 0.0) -> None:
        self.tracker = tracker
        self.forecaster = forecaster
        self._clock = clock
        self._max_detect_hz = max_detect_hz
        self._rate = DetectionRate(max_detect_hz)
        self._rates: dict[str, DetectionRate] = {"": self._rate}   # each camera's own cap, by name
        self._last: Optional[tuple[float, tuple[Track, ...]]] = None  # the last step's stamp and tracks

    @classmethod
    def build(cls, params: PipelineParams = PipelineParams(), ids: Optional[Callable[[], int]] = None,
              clock: Callable[[], float] = time.perf_counter, max_detect_hz: float = 0.0) -> "Pipeline":
        return cls(params.make_tracker(ids), params.make_forecaster(), clock, max_detect_hz)

    def reset(self) -> None:
        self.tracker.reset()
        self.forecaster.reset()
        for rate in self._rates.values():
            rate.reset()
        self._last = None

    def detect_due(self, stamp_s: float, camera: str = "") -> bool:
        """Should the frame at ``stamp_s`` get the detector and ``step``? False: ``coast`` it. Always True
        before a first ``step`` (nothing to coast) and with no cap. Each ``camera`` has its own cap."""
        return self._last is None or self._rate_of(camera).due(stamp_s)

    def _rate_of(self, camera: str) -> DetectionRate:
        rate = self._rates.get(camera)
        if rate is None:
            rate = self._rates[camera] = DetectionRate(self._max_detect_hz)
        return rate

    def set_forecaster(self, forecaster: Forecaster) -> None:
        """Swap horizons, predictor or collision thresholds live; the next ``step`` uses the new one."""
        self.forecaster = forecaster  # one attribute store: a step in flight keeps the one it read

    def step(self, tokens: Sequence[Token], stamp_s: float, robot: RobotState,
             visible: Optional[Callable[[float, float], bool]] = None, camera: str = "",
             seen_s: Optional[float] = None) -> Frame:
        """Tracks and forecasts at ``stamp_s``. With several cameras: ``visible`` (the tracker's rule: a
        track the camera cannot see is not missed), ``camera`` whose cap the detection counts against, and
        ``seen_s`` its own stamp when that is a little before ``stamp_s`` (FrameProcessor's reorder rule)."""
        t0 = self._clock()
        tracks = self.tracker.update(tokens, stamp_s) if visible is None else \
            self.tracker.update(tokens, stamp_s, visible=visible)
        t1 = self._clock()
        forecasts = self.forecaster.forecast(tracks, robot, stamp_s)
        t2 = self._clock()
        self._last = (stamp_s, tuple(tracks))
        self._rate_of(camera).detected(stamp_s if seen_s is None else seen_s)
        return Frame(stamp_s=stamp_s, tokens=tuple(tokens), tracks=tuple(tracks), forecasts=tuple(forecasts),
                     robot=robot, timings_ms={"tracking": (t1 - t0) * 1e3, "prediction": (t2 - t1) * 1e3,
                                              "total": (t2 - t0) * 1e3})

    def coast(self, stamp_s: float, robot: RobotState) -> Frame:
        """A frame without detections: the last step's tracks moved to ``stamp_s``, forecast from the robot's
        pose now. The tracker is not touched (no miss is counted: nothing was looked for), so its next
        ``step`` goes on from its last measurement. Raises ValueError before any ``step`` or at a stamp
        before the last one."""
        if self._last is None:
            raise ValueError("coast needs a step first (none since the start or the last reset)")
        last_s, tracks = self._last
        if not stamp_s >= last_s:
            raise ValueError(f"coast to {stamp_s} s, before the last step at {last_s} s")
        t0 = self._clock()
        moved = tuple(coasted(t, stamp_s - last_s) for t in tracks)
        forecasts = self.forecaster.forecast(moved, robot, stamp_s)
        t1 = self._clock()
        return Frame(stamp_s=stamp_s, tokens=(), tracks=moved, forecasts=tuple(forecasts), robot=robot,
                     timings_ms={"prediction": (t1 - t0) * 1e3, "coast": (t1 - t0) * 1e3}, detected=False)

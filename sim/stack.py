"""The real stack behind the runner's ``supervise`` callable: egomotion -> pipeline -> supervisor service.

A thin adapter, the same wiring the ROS nodes do, minus ROS: odometry goes to the real ``Egomotion``
and to ``SupervisorService.on_odom``; a frame's tokens are put into the odom frame through the pose
interpolated at the image stamp (their camera-frame point is what the lexical step measured), run
through ``Pipeline.step`` (or coasted, ``Pipeline.coast``, on a frame the detector is not due on:
``detector.max_rate_hz``, as the perception node does) and handed to ``on_frame``; the navigator's command goes through
``on_command`` and the watchdog ``tick``. The service's clock is the simulated time, so timeouts,
holds and event stamps all run at simulated time.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional


from perception.types import OdomSample
from sim.sensors.token_sensor import CameraMount, TokenFrame
from sim.world.world import Cmd
from supervisor.build import build_service
from supervisor.config import Config
from supervisor.events.writer import EventWriter
from supervisor.gate import Command
from supervisor.perception_factory import build_egomotion, build_pipeline, follow_config


class StackSupervisor:
    """``supervise(requested, frame, odom, t_s) -> Cmd`` over the real perception and supervisor.

    ``events_path`` is the SQLite event log (default: the config's); call ``close()`` at the end to
    flush it. The camera mount of the simulated sensor must be ``mount()`` so that both agree.
    """

    def __init__(self, config: Optional[Config] = None, events_path: Optional[str | Path] = None) -> None:
        self.config = cfg = config or Config()
        self.now_s = 0.0
        clock = self._clock
        if events_path is not None:
            cfg = self.config = cfg.model_copy(update={"events": cfg.events.model_copy(update={"path": str(events_path)})})
        self.events = EventWriter.from_config(cfg.events, clock=clock)
        self.service = build_service(cfg, clock=clock, events=self.events)
        self.history = self.service.history
        self.service.start()
        self.pipeline = build_pipeline(cfg)
        follow_config(self.service, self.pipeline)  # the demo's PATCH /config reaches the forecaster
        self.egomotion = build_egomotion(cfg)
        self.dropped_frames = 0
        self.frames = 0
        self.last_frame = None

    def _clock(self) -> float:
        return self.now_s

    def mount(self, **overrides) -> CameraMount:
        """The simulated camera mount matching this config's camera extrinsic and range."""
        return CameraMount.from_config(self.config.camera, **overrides)

    @property
    def state(self) -> str:
        return self.service.state.value

    def __call__(self, requested: Cmd, frame: Optional[TokenFrame], odom: Optional[OdomSample], t_s: float) -> Cmd:
        self.now_s = t_s
        if odom is not None:
            if self.egomotion.add(odom).reset_needed:
                self.pipeline.reset()
            self.service.on_odom(odom)
        if frame is not None:
            self._frame(frame)
        self.service.tick(t_s)
        out = self.service.on_command(Command(linear_x=requested.v_mps, angular_z=requested.w_radps), t_s)
        return Cmd(out.linear_x, out.angular_z)

    def _frame(self, frame: TokenFrame) -> None:
        robot = self.egomotion.pose_at(frame.stamp_s)
        if robot is None:  # stamped outside the odometry history: cannot be put in odom, drop it
            self.dropped_frames += 1
            self.service.note_dropped_frames(1)
            return
        if not self.pipeline.detect_due(frame.stamp_s):
            self._publish(self.pipeline.coast(frame.stamp_s, robot), robot, frame.stamp_s)
            return
        tokens = []
        for tok in frame.tokens:
            if tok.position_cam is not None:
                (p,) = self.egomotion.extrinsic.optical_to_odom([tok.position_cam], robot)
                tok = dataclasses.replace(tok, position=(float(p[0]), float(p[1]), float(p[2])))
            tokens.append(tok)
        self._publish(self.pipeline.step(tokens, frame.stamp_s, robot), robot, frame.stamp_s)

    def _publish(self, result, robot, stamp_s: float) -> None:
        self.service.on_frame(result.tracks, result.forecasts, robot, stamp_s, result.timings_ms)
        self.frames += 1
        self.last_frame = result

    def close(self) -> None:
        self.service.close()

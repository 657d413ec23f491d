"""The real stack behind the runner's ``supervise`` callable: egomotion -> pipeline -> supervisor service.

A thin adapter, the same wiring the ROS nodes do, minus ROS: odometry goes to the real ``Egomotion``
and to ``SupervisorService.on_odom``; a frame's tokens are put into the odom frame through the pose
interpolated at the image stamp (their camera-frame point is what the lexical step measured), run
through ``Pipeline.step`` (or coasted, ``Pipeline.coast``, on a frame the detector is not due on:
``detector.max_rate_hz``, as the perception node does) and handed to ``on_frame``. With two cameras (the config's
``cameras:``, the run's ``rear_mount``) both cameras' tokens of an instant go to the tracker in one update (the
sim's cameras are synchronised), each through its own mount, and the service gets each camera's view of that
frame (coverage, supervisor/coverage.py); a coasted frame gives none (the detector did not look). The
navigator's command goes through
``on_command`` and the watchdog ``tick``. The service's clock is the simulated time, so timeouts,
holds and event stamps all run at simulated time.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Optional


from perception.egomotion import CameraExtrinsic
from perception.types import CameraView, OdomSample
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
        self.sources = {c.name: c for c in cfg.camera_sources()}
        self._extrinsics = {n: CameraExtrinsic(tuple(c.translation_m), tuple(c.rpy_rad)) for n, c in self.sources.items()}
        self._half_fov: dict[str, float] = {}
        self.dropped_frames = 0
        self.frames = 0
        self.last_frame = None

    def _clock(self) -> float:
        return self.now_s

    def mount(self, name: Optional[str] = None, **overrides) -> CameraMount:
        """The simulated camera mount matching this config's camera (the first, or ``name``): extrinsic, range."""
        source = self.sources[name] if name is not None else next(iter(self.sources.values()))
        mount = CameraMount.from_config(source, **overrides)
        self._half_fov[source.name] = mount.half_fov_rad   # the views say what the simulated optics see
        return mount

    def rear_name(self) -> Optional[str]:
        """The second camera's name (None with one camera): the run's ``rear_mount`` is ``mount(rear_name())``."""
        return list(self.sources)[1] if len(self.sources) > 1 else None

    def _views(self, frame: TokenFrame, robot) -> list[CameraView]:
        """Each camera's ground sector at the frame, from its mount and the pose at the image stamp."""
        out = []
        for name, src in self.sources.items():
            if name != self._first and all(name != n for n, _ in frame.more):
                continue   # that camera sent nothing this frame
            tx, ty, _ = src.translation_m
            c, s = math.cos(robot.yaw), math.sin(robot.yaw)
            out.append(CameraView(name, frame.stamp_s, robot.x + c * tx - s * ty, robot.y + s * tx + c * ty,
                                  robot.yaw + src.rpy_rad[2], self._half_fov_of(name), src.max_range_m))
        return out

    def _half_fov_of(self, name: str) -> float:
        if name not in self._half_fov:
            self.mount(name)
        return self._half_fov[name]

    @property
    def _first(self) -> str:
        return next(iter(self.sources))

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
            self._publish(self.pipeline.coast(frame.stamp_s, robot), robot, frame.stamp_s, [])
            return
        tokens = []
        for name, toks in ((self._first, frame.tokens), *frame.more):
            extrinsic = self._extrinsics[name] if name in self._extrinsics else None
            for tok in toks:
                if extrinsic is None:
                    continue   # a camera the config does not know: its tokens cannot be placed
                if tok.position_cam is not None:
                    (p,) = extrinsic.optical_to_odom([tok.position_cam], robot)
                    tok = dataclasses.replace(tok, position=(float(p[0]), float(p[1]), float(p[2])))
                tokens.append(tok)
        self._publish(self.pipeline.step(tokens, frame.stamp_s, robot), robot, frame.stamp_s,
                      self._views(frame, robot))

    def _publish(self, result, robot, stamp_s: float, views: list[CameraView]) -> None:
        self.service.on_frame(result.tracks, result.forecasts, robot, stamp_s, result.timings_ms,
                              views[0] if views else None)
        for view in views[1:]:
            self.service.on_view(view)
        self.frames += 1
        self.last_frame = result

    def close(self) -> None:
        self.service.close()

"""The one wiring of a supervisor service, for every composition root (deepspatial run and replay, the
simulator, benchmarks, tests): the config's event writer and reader, the one navigation window, and the
episode recorder (a NullRecorder when recording is off), all on the one injected clock.
"""
from __future__ import annotations

import time
from typing import Callable, Optional

from supervisor.config import Config
from supervisor.core import SupervisorService
from supervisor.events.reader import EventReader
from supervisor.events.writer import EventWriter
from supervisor.recording.null import NullRecorder, Recorder
from supervisor.recording.window import NavigationWindow


def build_recorder(cfg: Config, window: NavigationWindow, events_path, clock: Callable[[], float],
                   isolated: bool = False, ros_args: Optional[list[str]] = None) -> Recorder:
    """The episode recorder ``cfg.recording`` asks for, reading ``window``, recording every camera; a
    NullRecorder when it is off. ``isolated``: its frames, encoding and writing in a child process with its
    own ROS node (supervisor/recording/process.py: ``deepspatial run``; ``ros_args`` its node's remaps and
    namespace); else all in this process (the simulator, replay, tests: no ROS)."""
    if not cfg.recording.enabled:
        return NullRecorder()
    # imported here: rosbags and Pillow load only where a service records
    from supervisor.recording.recorder import EpisodeRecorder, recordings_dir

    cameras = {c.name: c.color_topic for c in cfg.camera_sources()}
    where = recordings_dir(cfg.recording, events_path)
    if isolated:
        from supervisor.recording.process import RecorderProcess

        return RecorderProcess(cfg.recording, where, window, ros=cfg.ros, clock=clock, cameras=cameras,
                               ros_args=ros_args)
    return EpisodeRecorder(cfg.recording, where, window, ros=cfg.ros, clock=clock, cameras=cameras)


def build_service(config: Optional[Config] = None, *, clock: Callable[[], float] = time.time,
                  events: Optional[EventWriter] = None,
                  episode_key: Optional[Callable[[], str]] = None,
                  isolate_recorder: bool = False, ros_args: Optional[list[str]] = None) -> SupervisorService:
    """A service for ``config`` (default: the defaults); ``events`` defaults to the writer ``config.events``
    names. Not started: ``start()`` opens the log and the recorder (and fails there when they are unusable).
    ``isolate_recorder``, ``ros_args``: see ``build_recorder``."""
    cfg = config or Config()
    events = events if events is not None else EventWriter.from_config(cfg.events, clock=clock)
    window = NavigationWindow(cfg.events.snapshot_s)
    history = EventReader(events.path, recordings_dir=cfg.recording.dir)
    return SupervisorService(cfg, clock=clock, events=events, history=history, window=window,
                             recorder=build_recorder(cfg, window, events.path, clock, isolate_recorder, ros_args),
                             episode_key=episode_key)

"""Serve an app over real HTTP on a free port for the API tests (uvicorn through api.server.ApiServer)."""
from __future__ import annotations

import contextlib
import threading
import time

import httpx

from api.app import create_app
from api.server import ApiServer
from supervisor.config import ApiSettings


@contextlib.contextmanager
def serve(service, token=None, server_options=None, **settings):
    """Yield an httpx.Client bound to the app served on 127.0.0.1:<free port>; stop the server after.
    ``server_options``: ApiServer's own keywords (``header_timeout_s``)."""
    app = create_app(service, ApiSettings(port=0, **settings), token)
    server = ApiServer(app, "127.0.0.1", 0, **(server_options or {})).start()
    try:
        with httpx.Client(base_url=server.url, timeout=10.0) as client:
            client.server = server
            yield client
    finally:
        server.stop()


def wait_for(predicate, timeout_s=5.0, interval_s=0.02, what="condition"):
    """Poll ``predicate`` until it returns a truthy value; fail with ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(interval_s)



@contextlib.contextmanager
def real_service(tmp_path, config=None, clock=time.time):
    """The real supervisor service (supervisor.core) over a real SQLite event log in ``tmp_path``."""
    from supervisor.build import build_service
    from supervisor.config import Config
    from supervisor.events.writer import EventWriter

    cfg = config or Config()
    log = EventWriter(tmp_path / "events.sqlite", clock=clock)
    service = build_service(cfg, clock=clock, events=log)
    service.start()
    try:
        yield service
    finally:
        service.close()


class ScenePlayer:
    """A scripted scene fed through the service's real inputs at ``rate_hz``: odometry of a robot parked at
    the origin facing +x, cruise commands from a stand-in navigation stack, and perception frames from the
    real pipeline (tokens -> tracker -> forecaster). A potted plant stands to the right (a static object);
    ``approach()`` sends a person walking at the robot."""

    def __init__(self, service, rate_hz=10.0, start_x_m=8.0, speed_mps=1.0, stop_x_m=1.2,
                 static=(("potted plant", 3.0, -1.5),)):
        from supervisor.perception_factory import build_pipeline

        self.service = service
        self.period_s = 1.0 / rate_hz
        self.start_x_m, self.speed_mps, self.stop_x_m = start_x_m, speed_mps, stop_x_m
        self.static = tuple(static)
        self.pipeline = build_pipeline(service.config())
        self.approach_t0 = None
        self.outputs = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="scene", daemon=True)

    def approach(self):
        self.approach_t0 = time.time()

    def person_x_m(self, now_s):
        if self.approach_t0 is None:
            return None
        return max(self.stop_x_m, self.start_x_m - self.speed_mps * (now_s - self.approach_t0))

    def _run(self):
        from perception.types import Box, OdomSample, RobotState, Token
        from supervisor.gate import Command

        while not self._stop.is_set():
            now = time.time()
            self.service.on_odom(OdomSample(now, 0.0, 0.0, 0.0, 0.0, 0.0))
            robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0, now)
            x = self.person_x_m(now)
            tokens = [] if x is None else [Token(
                "person", 0.9, Box(320.0, 240.0, 80.0, 200.0), now, position_cam=(0.2, 0.0, x),
                position=(x, 0.2, 0.9), hist_peak=120, hist_sum=16000.0, valid_points=400)]
            tokens += [Token(name, 0.8, Box(500.0, 300.0, 60.0, 90.0), now, position=(sx, sy, 0.4), hist_peak=60,
                             hist_sum=5000.0, valid_points=200) for name, sx, sy in self.static]
            frame = self.pipeline.step(tokens, now, robot)
            self.service.on_frame(frame.tracks, frame.forecasts, robot, now, frame.timings_ms)
            self.outputs.append(self.service.on_command(Command(0.4, 0.0, 0.0, 0.0, 0.0, 0.0), now))
            self.service.tick()
            self._stop.wait(self.period_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5.0)


def scene_player(service, **kw):
    return ScenePlayer(service, **kw)


def seed_events(service, events):
    """Record collision episodes (plain dicts: start_s, horizon_s, track_id, class_name and the Table II
    fields) in the service's real event log through its public ``record``, and wait until written."""
    from supervisor.events.records import EpisodeClose, EpisodeOpen

    for i, e in enumerate(events):
        key = f"seed-{i}"
        service.events.record(EpisodeOpen(
            key=key, start_s=e["start_s"], horizon_s=e["horizon_s"], track_id=e["track_id"],
            class_name=e["class_name"], alive=e["class_name"] in ("person", "dog"),
            predicted_distance_m=e["predicted_distance_m"], actual_distance_m=e["actual_distance_m"],
            robot_speed_mps=e["robot_speed_mps"], object_speed_mps=e["object_speed_mps"], object_heading_rad=3.1,
            decision="stop", state="stopped", reason="seeded", snapshot={"odom": [], "cmd": []}))
        service.events.record(EpisodeClose(key=key, end_s=e["start_s"] + 0.5))
    assert service.events.flush(10.0), "event log did not flush"


class _SimClock:
    def __init__(self, t0: float) -> None:
        self.t = t0

    def __call__(self) -> float:
        return self.t


def record_episodes(tmp_path, collide_at=(8.0,), seconds=16.0, frame_hz=10.0):
    """A real service over a real SQLite log in ``tmp_path`` driven on a simulated clock (odometry and
    commands at 20 Hz, 320x240 frames and perception at 10 Hz) with a person on a collision course at each
    time in ``collide_at``: its recorder writes each episode's MCAP. Returns the log's path once closed. The
    simulated clock ends at the wall clock's now, so a service opened on the log later keeps the rows (its
    retention pass would drop rows from 1970)."""
    import numpy as np

    from testbed.decision_fakes import forecast, robot, track
    from perception.types import OdomSample
    from supervisor.config import Config, merge
    from supervisor.build import build_service
    from supervisor.gate import Command

    db = tmp_path / "events.sqlite"
    t0 = round(time.time() - seconds, 3)
    clock = _SimClock(t0)
    cfg = merge(Config(), {"events": {"path": str(db)},
                           "recording": {"before_s": 4.0, "after_s": 3.0, "frame_hz": frame_hz}})
    svc = build_service(cfg, clock=clock)
    svc.start()
    rng = np.random.default_rng(7)
    try:
        for i in range(int(round(seconds / 0.05))):
            clock.t = now = round(clock.t + 0.05, 6)
            svc.on_odom(OdomSample(now, 0.1 * (now - t0), 0.0, 0.0, 0.1, 0.0))
            if i % 2 == 0:
                svc.on_image(now, rng.integers(0, 255, (240, 320, 3), dtype=np.uint8))
                r = robot(x=0.1 * (now - t0), v=0.1, stamp=now)
                tracks = [track(tid=1, pos=(r.x + 0.7, 0.0), stamp=now) for t in collide_at if t <= now - t0 < t + 1.0]
                svc.on_frame(tracks, [forecast(t, r) for t in tracks], r, now)
            svc.on_command(Command(0.3, 0.0, 0.0, 0.0, 0.0, 0.1), now)
            svc.tick(now)
        assert svc.recorder.flush(20.0), "the recorder did not finish"
    finally:
        svc.close()
    return db

"""`deepspatial demo`: the whole service on a simulated robot, watchable in a browser.

Simulator -> rendered RGB-D frames -> the real detector and lexical step (``sim.sensors.camera_sensor``; classes
without a photo sprite, the chair, through the token-level model in the same frames: ``sim.sensors.mixed_sensor``) ->
egomotion, tracker, predictor, policy, state machine, gate (``sim.stack``) -> the SQLite event log, with
the REST API and dashboard serving the same ``SupervisorService``. The simulation is paced to the wall
clock (``--fast``: as fast as the machine goes); its clock is the service's clock, so stamps are simulated
seconds. At the end: the Table II summary of what was logged, which simulated actor each logged episode
was about (by the tracks the run produced), where the log is and how to review it. Nothing is canned.
"""
from __future__ import annotations

import collections
import datetime
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from typing import Callable, Optional, Sequence, TextIO

from sim.sensors.token_sensor import TokenFrame
from sim.world.actors import Actor
from sim.world.world import Cmd

#: The built-in scene when none is named (``sim.world.showcase``).
DEFAULT_SCENARIO = "showcase"
#: A track is about an actor when their centres are this close (m), frame by frame.
ATTRIBUTION_RADIUS_M = 1.0


class TrackAttribution:
    """Which simulated actor each track id followed: per frame, each track's nearest actor within a radius;
    a track is about the actor it was nearest most often (None: a false positive)."""

    def __init__(self, actors: Sequence[Actor], radius_m: float = ATTRIBUTION_RADIUS_M) -> None:
        self.actors, self.radius_m = tuple(actors), float(radius_m)
        self._votes: dict[int, collections.Counter] = collections.defaultdict(collections.Counter)

    def observe(self, tracks, t_s: float) -> None:
        states = [s for s in (a.state_at(t_s) for a in self.actors) if s is not None]
        for tr in tracks:
            best = min(states, default=None,
                       key=lambda s: math.hypot(s.position[0] - tr.position[0], s.position[1] - tr.position[1]))
            if best is not None and math.hypot(best.position[0] - tr.position[0],
                                               best.position[1] - tr.position[1]) <= self.radius_m:
                self._votes[tr.id][best.name] += 1
            else:
                self._votes[tr.id][None] += 1

    def frames_by_actor(self) -> dict[Optional[str], int]:
        """How many track-frames followed each actor (None: tracks near no actor)."""
        out: collections.Counter = collections.Counter()
        for votes in self._votes.values():
            out.update(votes)
        return dict(out)

    def actor_of(self, track_id: Optional[int]) -> Optional[str]:
        votes = self._votes.get(track_id) if track_id is not None else None
        return votes.most_common(1)[0][0] if votes else None


class TimedDetector:
    """The detector with its wall time per frame (exponential average), for the status line."""

    def __init__(self, detector) -> None:
        self.detector, self.ms, self.frames = detector, None, 0

    def detect(self, image):
        t0 = time.perf_counter()
        out = self.detector.detect(image)
        ms = (time.perf_counter() - t0) * 1e3
        self.ms = ms if self.ms is None else self.ms + 0.1 * (ms - self.ms)
        self.frames += 1
        return out


class StatusLine:
    """One line rewritten in place on a terminal; a plain line every ``period_s`` otherwise."""

    def __init__(self, stream: TextIO, tty: Optional[bool] = None, period_s: float = 2.0) -> None:
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.period_s = period_s if not self.tty else 0.25
        self._last = -math.inf
        self._width = 0

    def due(self, now_s: float) -> bool:
        return now_s - self._last >= self.period_s

    def update(self, now_s: float, text: str) -> None:
        self._last = now_s
        if self.tty:
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()


class PacedStack:
    """The runner's ``supervise`` over a ``StackSupervisor``: paces simulated time to the wall clock,
    attributes tracks to actors and keeps the status line. ``speed`` None = unpaced."""

    def __init__(self, stack, attribution: TrackAttribution, status: StatusLine, detector: TimedDetector,
                 speed: Optional[float] = 1.0, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.stack, self.attribution, self.status, self.detector = stack, attribution, status, detector
        self.speed, self.clock, self.sleep = speed, clock, sleep
        self.wall0: Optional[float] = None
        self.t_s = 0.0
        self._frames_wall: collections.deque = collections.deque(maxlen=30)

    @property
    def state(self) -> str:
        return self.stack.state

    def __call__(self, requested: Cmd, frame: Optional[TokenFrame], odom, t_s: float) -> Cmd:
        if self.wall0 is None:
            self.wall0 = self.clock()
        frames = self.stack.frames
        out = self.stack(requested, frame, odom, t_s)
        self.t_s = t_s
        if self.stack.frames != frames:
            self.attribution.observe(self.stack.last_frame.tracks, t_s)
            self._frames_wall.append(self.clock())
        if self.speed is not None:
            ahead_s = self.wall0 + t_s / self.speed - self.clock()
            if ahead_s > 0:
                self.sleep(ahead_s)
        now = self.clock()
        if self.status.due(now):
            self.status.update(now, self.line(now))
        return out

    def frame_rate_hz(self) -> Optional[float]:
        w = self._frames_wall
        return (len(w) - 1) / (w[-1] - w[0]) if len(w) > 2 and w[-1] > w[0] else None

    def line(self, now: float) -> str:
        st = self.stack.service.status()
        tracks = self.stack.service.tracks()
        moving = sum(1 for t in tracks if t.get("dynamic") and (t.get("speed_mps") or 0.0) > 0.2)
        fps = self.frame_rate_hz()
        wall = now - (self.wall0 or now)
        det = f"{self.detector.ms:.0f} ms" if self.detector.ms is not None else "-"
        return (f"t {self.t_s:5.1f} s  state {st.state:<8} tracks {len(tracks):2d} ({moving} moving)  "
                f"{fps if fps is not None else 0.0:4.1f} frames/s  detector {det}  "
                f"episodes {len(self.stack.history.query(kind='collision', limit=10000)):3d} logged, "
                f"{st.open_episodes} open  x{(self.t_s / wall) if wall > 0 else 0.0:.2f} "
                f"real time")


def _run_dir(root: Path) -> Path:
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    d = root / f"demo-{stamp}-{os.getpid()}"
    d.mkdir(parents=True, exist_ok=False)
    return d


def episodes_by_actor(events: Sequence[dict], attribution: TrackAttribution) -> dict:
    """Logged collision episodes grouped by the simulated actor their track followed ("-": no actor)."""
    out: dict[str, list[dict]] = {}
    for e in events:
        out.setdefault(attribution.actor_of(e["track_id"]) or "-", []).append(e)
    return out


def run_demo(cfg, detector, scenario_name: str = DEFAULT_SCENARIO, duration_s: float = 60.0, port: Optional[int] = None,
             fast: bool = False, runs_dir: str | Path = "runs", camera_hz: float = 10.0, seed: int = 0,
             out: TextIO = sys.stdout) -> int:
    """Run the demo (see the module docstring); returns the exit status. ``cfg`` is a ``supervisor.config.Config``,
    ``detector`` the opened ONNX detector (``deepspatial.model_store.open_detector``: the caller finds the model)."""
    from api.server import start_api
    from sim.runner import RunConfig, run
    from sim.stack import StackSupervisor
    from sim.world import scenarios
    from sim.world.showcase import showcase
    from supervisor.config import merge

    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"--duration must be a positive number of seconds, got {duration_s}")
    scenario = showcase() if scenario_name == "showcase" else scenarios.get(scenario_name)
    detector = TimedDetector(detector)
    run_dir = _run_dir(Path(runs_dir))
    db = run_dir / "events.sqlite"
    cfg = merge(cfg, {"api": {"enabled": True, **({} if port is None else {"port": int(port)})},
                      "events": {"path": str(db)}})
    stack = StackSupervisor(cfg, db)
    server = None
    try:
        server = start_api(stack.service, cfg.api)
        url = server.url
        _announce(out, scenario, cfg, duration_s, fast, camera_hz, url)
        mount, sensor = _demo_sensor(stack, cfg, detector, scenario, seed, out)
        attribution = TrackAttribution(scenario.actors)
        status = StatusLine(out)
        paced = PacedStack(stack, attribution, status, detector, speed=None if fast else 1.0)
        log, interrupted = None, False
        t0 = time.monotonic()
        try:
            log = run(scenario, paced, RunConfig(seed=seed, camera_hz=camera_hz, duration_s=duration_s, mount=mount),
                      sensor=sensor)
        except KeyboardInterrupt:
            interrupted = True
        wall_s = time.monotonic() - t0
        status.finish()
    finally:
        stack.close()
        if server is not None:
            server.stop()
    summary = _report(out, scenario, paced, log, wall_s, interrupted)
    summary.update(duration_s=duration_s, events_db=str(db))
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    _print_review(out, db, run_dir / "summary.json", url)
    return 130 if interrupted else 0


def _announce(out: TextIO, scenario, cfg, duration_s: float, fast: bool, camera_hz: float, url: str) -> None:
    print(f"DeepSpatial demo: scenario {scenario.name} for {duration_s:g} s "
          f"({'unpaced' if fast else 'paced to the wall clock'}), camera {camera_hz:g} Hz, policy "
          f"{cfg.policy.kind}, tracker {cfg.tracker.kind}, predictor {cfg.prediction.kind}", file=out)
    print(f"  {scenario.description}", file=out)
    print(f"dashboard: {url}/   (API: {url}/api/v1/status)", file=out, flush=True)


def _demo_sensor(stack, cfg, detector: TimedDetector, scenario, seed: int, out: TextIO):
    """The camera mount and the mixed sensor: rendered frames through the detector for the classes with a photo
    sprite, the token-level model for the rest, in one field of view."""
    from sim.sensors.camera import SyntheticCamera
    from sim.sensors.camera_sensor import CameraSensor
    from sim.sensors.mixed_sensor import MixedSensor
    from sim.sensors.sprites import SPRITES
    from sim.sensors.token_sensor import SensorNoise, TokenSensor
    from supervisor.perception_factory import lexical_params

    camera = SyntheticCamera(seed=seed + 1)
    k = camera.intrinsics
    # One field of view for everything: the rendered camera's (the D435 colour stream), so the
    # token-level model and the metrics' "in view" agree with what the detector can see.
    mount = stack.mount(hfov_deg=math.degrees(2 * math.atan(k.width / 2 / k.fx)),
                        vfov_deg=math.degrees(2 * math.atan(k.height / 2 / k.fy)),
                        width_px=k.width, height_px=k.height)
    sensor = MixedSensor(CameraSensor(camera, detector, mount, lexical_params(cfg), on_image=stack.service.on_image),
                         TokenSensor(mount, SensorNoise(false_positive_rate=0.0), np.random.default_rng(seed + 2)))
    modelled = sorted({a.class_name for a in scenario.actors if a.class_name not in SPRITES})
    if modelled:
        print(f"  no photo sprite for {', '.join(modelled)}: rendered frames carry the people, the token-level "
              f"sensor model carries the {', '.join(modelled)} (same camera geometry, depth noise, misses)",
              file=out)
    return mount, sensor


def _report(out: TextIO, scenario, paced: PacedStack, log, wall_s: float, interrupted: bool) -> dict:
    """Print what the run did (the robot's metrics, Table II, episodes by actor); returns the run summary."""
    from sim.bench import metrics
    from supervisor.events.report import format_summary

    stack, detector, attribution = paced.stack, paced.detector, paced.attribution
    events = stack.history.query(kind="collision", limit=10000)
    by_actor = episodes_by_actor(events, attribution)
    print(f"\n{'interrupted' if interrupted else 'done'}: {paced.t_s:.1f} s simulated in {wall_s:.1f} s wall, "
          f"{stack.frames} frames through the detector ({detector.ms or 0.0:.0f} ms each on average), "
          f"final state {stack.state}", file=out)
    m = None
    if log is not None:
        m = metrics.summarize(log)
        print(f"robot: {m.collisions} collision(s) while moving, minimum clearance {m.min_clearance_m:.2f} m, "
              f"{m.stop_count} stop(s) ({m.stopped_time_s:.1f} s stopped, {m.unnecessary_stops} unnecessary)"
              + ("" if m.time_to_finish_s is None else f", route finished at {m.time_to_finish_s:.1f} s"), file=out)
    print("\nEvent log, DeepSpatial Table II (collision episodes per horizon):", file=out)
    print(format_summary(stack.history.summary()), file=out)
    print("\nEpisodes by simulated actor (each episode's track, matched to the actor it followed):", file=out)
    classes = {a.name: a.class_name for a in scenario.actors}
    tracked = attribution.frames_by_actor()
    for name in [a.name for a in scenario.actors] + (["-"] if "-" in by_actor else []):
        eps = by_actor.get(name, [])
        horizons = sorted({e["horizon_s"] for e in eps})
        print(f"  {name:<12} {classes.get(name, 'no actor (false positive)'):<14} tracked in "
              f"{tracked.get(None if name == '-' else name, 0):4d} frame(s)  {len(eps):3d} episode(s)"
              + (f"  horizons {', '.join(f'{h:g}' for h in horizons)} s" if eps else ""), file=out)
    return {
        "scenario": scenario.name, "simulated_s": paced.t_s, "wall_s": wall_s,
        "interrupted": interrupted, "frames": stack.frames, "detector_ms": detector.ms,
        "episodes_by_actor": {k: len(v) for k, v in by_actor.items()},
        "track_frames_by_actor": {k or "-": v for k, v in tracked.items()},
        "actor_classes": classes, "metrics": None if m is None else m.as_dict(),
        "table_ii": stack.history.summary(),
        "recordings": sorted({e["recording"] for e in events if e.get("recording")}),
        "recording_health": stack.service.status().recordings,
    }


def _print_review(out: TextIO, db: Path, summary_path: Path, url: str) -> None:
    print(f"\nevent log: {db}\nrun summary: {summary_path}\nreview it:\n"
          f"  deepspatial events summary --db {db}\n"
          f"  deepspatial events list --db {db} --kind collision\n"
          f"  deepspatial events export --db {db} --format csv -o events.csv\n"
          f"  deepspatial events plot ID --db {db}   (a picture of one episode; its MCAP recording opens in Foxglove)\n"
          f"  the API served during the run (and serves under `deepspatial run`): {url}/api/v1/events?kind=collision, "
          f"{url}/api/v1/events/summary", file=out)

"""The supervisor core without ROS: what the ROS node and the REST API wrap.

It holds the config, the policy, the state machine, the gate and the episode tracker; its collaborators
(event writer and reader, the navigation window, the episode recorder, the clock) are handed to it by the
composition root (supervisor/build.py wires them once). It is fed by three inputs: ``on_frame`` (a perception
cycle: tracks, forecasts, robot), ``on_odom`` and ``on_command`` (answered at once with the current state and
decision), plus ``tick`` (the watchdog timer). All public methods are thread-safe (one re-entrant lock) and
cheap: the event log writes on its own thread. Time: ``clock`` is injected (STYLE #9); input stamps must be in
the same timebase, and an input's age is ``clock() - its newest stamp``, so a late frame counts as stale.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import Callable, Optional, Sequence

from perception.codec import encode_scene
from perception.types import CameraView, Forecast, RobotState, Track
from policies.base import Action, Decision, Policy, predicted_collisions
from policies.registry import make_policy
from supervisor.config import Config, merge
from supervisor.coverage import Coverage, Verdict, view_from_mount
from supervisor.episodes import EpisodeTracker
from supervisor.events.reader import EventReader
from supervisor.events.records import EpisodeOpen, LogEvent
from supervisor.events.writer import EventWriter
from supervisor.gate import ZERO, Command, gate
from supervisor.input_stat import InputStat
from supervisor.live_config import ConfigListeners, check_runtime_change
from supervisor.machine import State, SupervisorMachine, Transition
from supervisor.recording.null import Recorder
from supervisor.recording.window import NavigationWindow
from supervisor.status import InputStatus, Status

# How long a config change or a reset waits for its row to be committed before it returns (a stalled disk
# does not hold the caller longer: the change is applied, and the log's health reports the stall).
_ON_RECORD_TIMEOUT_S = 2.0


class SupervisorService:
    """The pure supervisor: inputs in, gated command out, status / tracks / config / events for the API."""

    def __init__(self, config: Config, *, clock: Callable[[], float], events: EventWriter, history: EventReader,
                 window: NavigationWindow, recorder: Recorder,
                 episode_key: Optional[Callable[[], str]] = None) -> None:
        """Built by ``supervisor.build.build_service``; ``window`` is the one the recorder reads."""
        self._lock = threading.RLock()
        self._clock = clock
        self._config = cfg = config
        self.events = events
        self.history = history
        self.recorder = recorder
        self._window = window
        self._episode_listeners: list[Callable[[EpisodeOpen], None]] = []
        self._policy: Policy = self._build_policy(cfg)
        self._machine = SupervisorMachine(cfg.supervisor, clock=clock, listener=self._on_transition)
        self._episodes = EpisodeTracker(episode_key) if episode_key else EpisodeTracker()
        self._config_listeners = ConfigListeners()
        ahead = cfg.ros.max_future_stamp_s
        self._inputs = {"camera": InputStat(ahead), "odom": InputStat(ahead), "commands": InputStat()}
        self._zeros_from_s: Optional[float] = None   # the watchdog's first zero-worthy tick with no command yet
        self._zeroed_since_cmd = False
        self._failure: Optional[str] = None
        self._tracks: tuple[Track, ...] = ()
        self._forecasts: dict[int, Forecast] = {}
        self._egomotion = {"lvs_mps": 0.0, "avs_radps": 0.0}
        self._robot: Optional[dict] = None  # the latest odometry pose, for the dashboard
        self._timings_ms: dict[str, float] = {}
        self._dropped_frames = 0
        self._decision_counts = {a.value: 0 for a in Action}
        self._invalid_commands = 0
        self._cmd_was_invalid = False
        self._old_timeline_from_s: Optional[float] = None   # set when the clock goes back
        self._sources: tuple = (None, ())                   # (the config, its camera_sources())
        self._coverage = Coverage(cfg.coverage, cfg.robot)
        self._unseen_run = False          # the last command's sweep entered unseen ground (one event per run)
        self._unseen_commands = 0

    # ---- lifecycle -------------------------------------------------------------------------------------------

    def start(self) -> None:
        """Open the event log (raises EventLogError when the file is unusable: fail at start) and the recorder."""
        self.events.start()
        self.recorder.start()

    def close(self, timeout_s: float = 5.0) -> None:
        with self._lock:
            for op in self._episodes.close_all(self._clock()):
                self.events.record(op)
        self.events.close(timeout_s)
        self.recorder.close(timeout_s)

    # ---- inputs ----------------------------------------------------------------------------------------------

    def on_frame(self, tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState, stamp_s: float,
                 timings_ms: Optional[dict] = None, view: Optional[CameraView] = None) -> Decision:
        """One perception cycle: decide, step the machine, log episodes, remember the ground the camera saw
        (``view``; None with one camera: its mount from the frame's robot pose). Returns the policy's decision."""
        t0 = time.perf_counter()
        with self._lock:
            cam = self._inputs["camera"]
            if not math.isfinite(stamp_s) or (cam.last_s is not None and stamp_s <= cam.last_s) \
                    or self._from_old_timeline(stamp_s):
                self._dropped_frames += 1  # out of order or repeated: the newer frame already decided
                if view is not None and math.isfinite(stamp_s) and not self._from_old_timeline(stamp_s):
                    self._record_view(view, robot, stamp_s)   # another camera's frame of the same instant
                return self._machine.decision
            if not cam.seen(stamp_s, self._clock()):
                # stamped ahead of this clock: no evidence of a fresh scene; the machine faults on it
                self._machine.tick(*self._ages(), failure=self._input_failure())
                return self._machine.decision
            try:
                candidates = self._policy.candidates(tracks, forecasts, robot)
                decision = self._policy.decide(tracks, forecasts, robot, candidates)
                self._failure = None
            except Exception as err:  # fail closed: a broken policy is a fault, not a crash
                decision = Decision.stop(f"policy error: {type(err).__name__}")
                # it cleared nothing: every predicted collision is on record
                candidates = predicted_collisions(tracks, forecasts, robot, self._config.collision.threshold_m)
                self._failure = f"policy {self._policy.name} raised {type(err).__name__}: {err}"
            self._decision_counts[decision.action.value] += 1
            self._record_view(view, robot, stamp_s)
            self._machine.step(decision, *self._ages(), failure=self._input_failure(), stamp_s=stamp_s)
            state = self._machine.state.value
            self._window.add_scene(stamp_s, tracks, forecasts, robot)
            self.recorder.poll()
            for op in self._episodes.update(stamp_s, tracks, forecasts, robot, candidates, decision, state,
                                            self._window.snapshot):
                if isinstance(op, EpisodeOpen):
                    op = dataclasses.replace(op, recording=self.recorder.episode_opened(op.start_s, op.key))
                self.events.record(op)
                if isinstance(op, EpisodeOpen):
                    self._tell_episode_listeners(op)
            self._tracks = tuple(tracks)
            self._forecasts = {f.track_id: f for f in forecasts}
            self._timings_ms = {**(timings_ms or {}), "decision_ms": (time.perf_counter() - t0) * 1e3}
            return decision

    def on_view(self, view: CameraView) -> bool:
        """The ground one more camera saw at a frame whose tracks already came (cameras synchronised into one
        tracker update, as in the simulator). False when it is not a sector (counted in status)."""
        with self._lock:
            before = self._coverage.refused_views
            self._record_view(view, None, view.stamp_s)
            return self._coverage.refused_views == before

    def add_episode_listener(self, on_open: Callable[[EpisodeOpen], None]) -> None:
        """Call ``on_open(op)`` for every collision episode as it opens (the ROS node's collision alert).

        Called on the caller's thread of ``on_frame``, under the service lock: keep it short. A listener that
        raises is ignored: an alert must never break the control path or the log.
        """
        self._episode_listeners.append(on_open)

    def _tell_episode_listeners(self, op: EpisodeOpen) -> None:
        for on_open in self._episode_listeners:
            try:
                on_open(op)
            except Exception:  # noqa: BLE001 - see add_episode_listener
                pass

    def on_image(self, stamp_s: float, rgb) -> None:
        """A colour frame (H, W, 3 uint8) for the episode recorder: a few a second are kept, never encoded here."""
        self.recorder.add_frame(stamp_s, rgb)

    def note_dropped_frames(self, n: int = 1) -> None:
        """Perception dropped ``n`` frames (queue full, sync failure): counted in status."""
        with self._lock:
            self._dropped_frames += int(n)

    def on_odom(self, odom) -> None:
        """One odometry sample (perception.types.OdomSample or RobotState: stamp_s, x, y, yaw, v_mps, w_radps)."""
        values = (odom.stamp_s, odom.x, odom.y, odom.yaw, odom.v_mps, odom.w_radps)
        with self._lock:
            if not all(math.isfinite(v) for v in values) or self._from_old_timeline(odom.stamp_s):
                return  # a broken sample is not a fresh one: the watchdog will fault if nothing good follows
            if not self._inputs["odom"].seen(odom.stamp_s, self._clock()):
                return  # stamped ahead of this clock: no evidence of fresh odometry (tick reports it)
            self._window.add_odom(values)
            self._egomotion = {"lvs_mps": float(odom.v_mps), "avs_radps": float(odom.w_radps)}
            self._robot = dict(zip(("stamp_s", "x", "y", "yaw", "v_mps", "w_radps"), map(float, values)))

    def on_command(self, cmd: Command, stamp_s: float) -> Command:
        """Gate one input command now, with the current decision (and fresh watchdog ages)."""
        with self._lock:
            self._inputs["commands"].seen(stamp_s)
            self._zeroed_since_cmd = False
            self._machine.tick(*self._ages(), failure=self._input_failure())
            out = self._cover(cmd, gate(self._machine.state, self._machine.gate_decision, cmd), stamp_s)
            if not cmd.is_finite():
                self._invalid_commands += 1
                if not self._cmd_was_invalid:  # one event per run of bad commands, not one per message
                    self.events.record(LogEvent("command", stamp_s, "non-finite input command: output zero",
                                                {"in": cmd.as_dict()}, state=self._machine.state.value))
                self._cmd_was_invalid = True
            else:
                self._cmd_was_invalid = False
            self._window.add_command(stamp_s, cmd.as_tuple(), out.as_tuple())
            return out

    def _record_view(self, view: Optional[CameraView], robot: Optional[RobotState], stamp_s: float) -> None:
        """(Under the lock.) A frame's view; a view-less frame is the one camera's, seen from its mount."""
        if self._sources[0] is not self._config:   # built once per config (pydantic models: 150 us a frame)
            self._sources = (self._config, self._config.camera_sources())
        sources = self._sources[1]
        if view is None and len(sources) == 1 and robot is not None:
            try:
                view = view_from_mount(sources[0], robot, stamp_s)
            except (TypeError, ValueError, AttributeError):
                view = None
        if view is not None and view.stamp_s <= self._clock() + self._config.ros.max_future_stamp_s:
            self._coverage.record(view)   # a view from ahead of this clock is no evidence (counted as refused)
        elif view is not None:
            self._coverage.refused_views += 1

    def _cover(self, cmd: Command, gated: Command, stamp_s: float) -> Command:
        """(Under the lock.) The coverage limit on the gated command (supervisor/coverage.py), never faster
        than ``gated``; an error zeroes it. The first limited command of a run is an ``unseen_ground`` event."""
        if gated == ZERO:
            self._unseen_run = False
            return gated
        r = self._robot
        pose = RobotState(r["x"], r["y"], r["yaw"]) if r is not None else None
        try:
            verdict = self._coverage.check(gated, pose, self._clock())
        except Exception as err:  # noqa: BLE001 - fail closed: a broken check sends zero
            verdict = Verdict(True, ZERO, f"check failed: {type(err).__name__}")
        out = verdict.out
        if any(abs(o) > abs(g) or o * g < 0 for o, g in zip(out.as_tuple(), gated.as_tuple())):
            out = ZERO   # never faster than the gate, never the other way
        if verdict.unseen:
            self._unseen_commands += 1
            if not self._unseen_run:
                mode = self._config.coverage.unseen
                self.events.record(LogEvent(
                    "unseen_ground", stamp_s,
                    f"command enters ground no camera saw within {self._config.coverage.max_age_s:g} s "
                    f"({verdict.direction}): {mode}",
                    {"in": cmd.as_dict(), "gated": gated.as_dict(), "out": out.as_dict(), "mode": mode,
                     "direction": verdict.direction, "unseen_points": verdict.unseen_points,
                     "swept_points": verdict.swept_points, "fastest_mps": verdict.fastest_mps,
                     "view_ages_s": self._coverage.ages(self._clock())},
                    state=self._machine.state.value))
        self._unseen_run = verdict.unseen
        return out

    def tick(self, stamp_s: Optional[float] = None) -> Optional[Command]:
        """The watchdog: re-check input ages; ZERO to publish when inputs are stale or commands stopped.

        Zeros go out for ``supervisor.stop_pub_timeout_s`` after the last command (Nav2's collision monitor's
        meaning), at least one, then nothing until the next command, so another velocity source (teleop,
        docking) can drive the base while navigation is idle. With no command yet, the first tick that would
        publish zero starts that window."""
        with self._lock:
            state = self._machine.tick(*self._ages(), failure=self._input_failure())
            self.recorder.poll()
            now = self._clock()
            sup = self._config.supervisor
            cmd_age = self._inputs["commands"].age_s(now)
            if not (state is State.FAULT or cmd_age is None or cmd_age > sup.cmd_timeout_s):
                return None
            if cmd_age is None:
                if self._zeros_from_s is None:
                    self._zeros_from_s = now
                cmd_age = now - self._zeros_from_s
            if self._zeroed_since_cmd and cmd_age > sup.stop_pub_timeout_s:
                return None   # zeros for stop_pub_timeout_s, then silence
            self._zeroed_since_cmd = True
            return ZERO

    def _input_failure(self) -> Optional[str]:
        """(Under the lock.) The failure the machine sees: the policy's, else an input stamped ahead of this
        clock (no evidence it is fresh: fault, and the reason says so)."""
        if self._failure is not None:
            return self._failure
        return (self._inputs["camera"].ahead_reason("perception")
                or self._inputs["odom"].ahead_reason("odometry"))

    def _ages(self) -> tuple[Optional[float], Optional[float]]:
        """Perception's and odometry's ages; both None (nothing fresh) while the clock reads 0: under
        ``use_sim_time`` that is no time yet (no /clock), and inputs stamped on the simulated timeline that
        came first are kept (``InputStat.arrived``) but are no evidence of freshness until it runs."""
        now = self._clock()
        if now <= 0.0:
            return None, None
        return self._inputs["camera"].age_s(now), self._inputs["odom"].age_s(now)

    def clock_went_back(self, reason: str) -> None:
        """The clock stepped back (a bag looped, the simulator restarted): every stamp seen so far is from
        the future. Forget them and fault until perception and odometry are fresh on the new timeline."""
        with self._lock:
            now = self._clock()
            newest = max((st.last_s for st in self._inputs.values() if st.last_s is not None), default=now)
            # messages of the old timeline still in flight are not fresh inputs: halfway between the two
            # timelines is the line, until the new clock reaches it
            self._old_timeline_from_s = now + max(0.0, newest - now) / 2
            self._coverage.reset()
            self._forget_inputs("clock", reason)

    def resume(self, reason: str) -> None:
        """The gate comes back (a managed node activated): inputs from before the pause are not evidence now,
        so fault until perception and odometry are fresh again, then release through holding as usual."""
        with self._lock:
            self._forget_inputs("lifecycle", reason)

    def pause(self, reason: str) -> bool:
        """The gate goes off (a managed node deactivated, cleaned up, shut down, or in error): every open
        collision episode is closed now and the transition is on record before the caller goes on. False
        when the log could not commit it (closed, stalled, failing): the caller's transition is then an error."""
        with self._lock:
            now = self._clock()
            for op in self._episodes.close_all(now):
                self.events.record(op)
            queued = self.events.record(LogEvent("lifecycle", now, reason, {}, state=self._machine.state.value))
        return queued is not None and self.events.flush(_ON_RECORD_TIMEOUT_S)

    def _forget_inputs(self, kind: str, reason: str) -> None:
        """(Under the lock.) Forget every input's stamps and fault until both are fresh (the next decided
        frame clears the failure; commands are zero until a new one comes)."""
        for stat in self._inputs.values():
            stat.restart()
        self._failure = f"{reason}: waiting for fresh inputs"
        self._zeros_from_s, self._zeroed_since_cmd = None, False
        # an activation is not a fault to latch (latch_faults); a clock step is
        self._machine.tick(*self._ages(), failure=self._failure, latch=kind != "lifecycle")
        self.events.record(LogEvent(kind, self._clock(), reason, {}, state=self._machine.state.value))

    def _from_old_timeline(self, stamp_s: float) -> bool:
        """A stamp from before the clock went back, still in flight (see ``clock_went_back``)."""
        line = self._old_timeline_from_s
        if line is None or self._clock() >= line:
            self._old_timeline_from_s = None
            return False
        return stamp_s >= line

    # ---- what the API needs -------------------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self._machine.state

    def status(self) -> Status:
        """A frozen snapshot of the supervisor (supervisor/status.py; the README lists its JSON keys)."""
        with self._lock:
            now = self._clock()
            last = self._machine.last_transition
            return Status(
                state=self._machine.state.value,
                state_since_s=self._machine.state_since_s,
                time_in_state_s=max(0.0, now - self._machine.state_since_s),
                robot=dict(self._robot) if self._robot else None,
                latched=self._machine.latched,
                policy=self._policy.name,
                decision=self._machine.decision,
                decision_counts=dict(self._decision_counts),
                inputs_fresh=self._machine.inputs_fresh(),
                failure=self._failure,
                inputs={k: InputStatus(**v.as_dict(now)) for k, v in self._inputs.items()},
                egomotion=dict(self._egomotion),
                frame_timings_ms=dict(self._timings_ms),
                dropped_frames=self._dropped_frames,
                invalid_commands=self._invalid_commands,
                open_episodes=len(self._episodes.open_keys),
                last_transition=last.as_dict() if last is not None else None,
                events=self.events.health(),
                recordings=self.recorder.health(),
                coverage=self._coverage_status(now),
            )

    def _coverage_status(self, now: float) -> dict:
        """(Under the lock.) The mode, whether the last command was limited, and each camera's view age."""
        cov = self._config.coverage
        return {"mode": cov.unseen, "limiting": self._unseen_run, "unseen_commands": self._unseen_commands,
                "refused_views": self._coverage.refused_views,
                "cameras": {name: {"view_age_s": age, "fresh": age <= cov.max_age_s}
                            for name, age in self._coverage.ages(now).items()}}

    def tracks(self) -> list[dict]:
        """The latest tracks (perception.codec form), each with its ``forecast`` (or None)."""
        return encode_scene(*self.scene())

    def scene(self) -> tuple[tuple[Track, ...], dict[int, Forecast]]:
        """The latest tracks and forecasts by track id, as they are (immutable; replaced, never mutated)."""
        with self._lock:
            return self._tracks, self._forecasts

    def config(self) -> Config:
        with self._lock:
            return self._config

    def add_config_listener(self, prepare: Callable[[Config], Optional[Callable[[], None]]]) -> None:
        """Let a part outside the service (the perception pipeline) follow live config changes, atomically.

        ``prepare(new)`` builds what it needs from the new config and returns a ``commit()`` to swap it in
        (or None when nothing of its concern changed). Every prepare runs before anything is swapped, so a
        prepare that raises rejects the whole change and nothing changes anywhere.
        """
        self._config_listeners.add(prepare)

    def apply_config(self, patch: dict, source: str = "local") -> Config:
        """Validate ``patch`` through ``supervisor.config.merge`` and apply it atomically, or raise ConfigError
        (ConfigRefused: valid, but restart-only or weakening; ``check_runtime_change``). ``source`` names who
        asked (``ROS parameter``, ``REST 10.0.0.5``) in the config event."""
        with self._lock:
            old = self._config
            new = merge(old, patch)  # raises ConfigError naming the key; nothing changed yet
            changed = check_runtime_change(old, new)
            policy = self._policy
            if new.policy != old.policy or new.collision.threshold_m != old.collision.threshold_m:
                policy = self._build_policy(new)
                if policy.name == self._policy.name and hasattr(policy, "last_decision"):
                    policy.reset(self._policy.last_decision)  # keep the paper policy's held decision
            commit = self._config_listeners.prepare(new)
            # everything built: swap
            self._config, self._policy = new, policy
            commit()
            self._machine.configure(new.supervisor)
            self._coverage.configure(new.coverage)
            self._window.configure(snapshot_s=new.events.snapshot_s)
            self.recorder.configure(new.recording)
            self.events.retention_days, self.events.max_size_mb = new.events.retention_days, new.events.max_size_mb
            self.events.record(LogEvent("config", self._clock(),
                                        f"config changed by {source}: {', '.join(changed) or 'nothing'}",
                                        {"patch": patch, "changed": changed, "source": source},
                                        state=self._machine.state.value))
        self.events.flush(_ON_RECORD_TIMEOUT_S)  # on record before the caller hears "applied"
        return new

    def reset(self) -> bool:
        """Clear a (latched) fault if the inputs are fresh again. True when the machine left fault."""
        with self._lock:
            was = self._machine.state
            p, o = self._ages()
            ok = self._failure is None and p is not None and o is not None and self._machine.reset(p, o)
            self.events.record(LogEvent("reset", self._clock(), "operator reset " + ("accepted" if ok else "refused"),
                                        {"from": was.value, "accepted": ok}, state=self._machine.state.value))
        self.events.flush(_ON_RECORD_TIMEOUT_S)
        return ok

    # ---- internals -------------------------------------------------------------------------------------------

    @staticmethod
    def _build_policy(cfg: Config) -> Policy:
        return make_policy(params=cfg.policy, threshold_m=cfg.collision.threshold_m)

    def _on_transition(self, rec: Transition) -> None:
        decision = self._machine.decision.action.value
        self.events.record(LogEvent("transition", rec.stamp_s, rec.reason, rec.as_dict(), state=rec.dest.value,
                                    decision=decision))
        self._window.add_state(rec.stamp_s, {**rec.as_dict(), "decision": decision})
        if rec.dest is State.FAULT:
            p, o = self._ages()
            self.events.record(LogEvent("fault", rec.stamp_s, rec.reason,
                                        {"perception_age_s": p, "odom_age_s": o, "failure": self._failure,
                                         "from": rec.source.value}, state=rec.dest.value, decision=decision))

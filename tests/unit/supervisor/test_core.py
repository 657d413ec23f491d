"""The pure supervisor core, driven by a scripted scenario on an injected clock with a real event log."""
import dataclasses
import json
import math

import pytest

from perception.types import OdomSample
from policies.base import Action
from supervisor.build import build_service
from supervisor.config import Config, ConfigError, merge
from supervisor.gate import ZERO, Command
from supervisor.machine import State
from supervisor.status import status_json
from testbed.decision_fakes import forecast, robot, track

CMD = Command(0.3, 0.0, 0.0, 0.0, 0.0, 0.1)


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


class Rig:
    """Feeds the service like a robot would: odometry and commands at 20 Hz, perception at 10 Hz."""

    def __init__(self, tmp_path, **supervisor):
        cfg = merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")},
                               "supervisor": {"release_cycles": 3, "resume_hold_s": 1.0, **supervisor}})
        self.clock = Clock()
        self.svc = build_service(cfg, clock=self.clock)
        self.svc.start()
        self.outputs = []
        self.frames = True

    def run(self, seconds, objects=lambda t: [], cmd=CMD):
        """Advance ``seconds`` in 50 ms steps; ``objects(t)`` gives the tracks of a frame."""
        for _ in range(int(round(seconds / 0.05))):
            self.clock.t = round(self.clock.t + 0.05, 6)
            now = self.clock.t
            r = robot(v=0.0, stamp=now)
            self.svc.on_odom(OdomSample(now, 0.0, 0.0, 0.0, 0.0, 0.0))
            if self.frames and round(now * 20) % 2 == 0:
                tracks = objects(now)
                self.svc.on_frame(tracks, [forecast(t, r) for t in tracks], r, now)
            self.outputs.append((now, self.svc.on_command(cmd, now), self.svc.state))
        return self.outputs[-1]

    def events(self, **kw):
        assert self.svc.events.flush()
        return self.svc.history.query(limit=1000, **kw)


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.svc.close()


def test_scripted_scenario_stop_log_hold_resume(rig):
    # no objects: commands pass unchanged
    _, out, state = rig.run(1.0)
    assert state is State.CLEAR and out == CMD

    # a person 3 m ahead walking straight at the robot at 1 m/s -> stop, zero within one command cycle
    start = rig.clock.t
    heading = lambda t: [track(7, pos=(3.0 - (t - start), 0.0), vel=(-1.0, 0.0), stamp=t)]
    rig.run(0.1, heading)
    stop_at = next(t for t, o, s in rig.outputs if t > start and s is State.STOPPED)
    first_zero = next(t for t, o, s in rig.outputs if t > start and o == ZERO)
    assert first_zero == stop_at and stop_at - start <= 0.1 + 1e-9
    rig.run(0.5, heading)
    assert rig.svc.state is State.STOPPED and rig.svc.status().decision.track_id == 7

    # the person turns away (now at ~2.3 m, walking off sideways and away): continue, but only after the hold
    turn = rig.clock.t
    away = lambda t: [track(7, pos=(2.3 + 0.7 * (t - turn), 0.7 * (t - turn)), vel=(0.7, 0.7), stamp=t)]
    rig.run(0.1, away)
    assert rig.svc.state is State.HOLDING
    rig.run(0.8, away)
    assert rig.svc.state is State.HOLDING and rig.outputs[-1][1] == ZERO     # 0.9 s < resume_hold_s
    rig.run(0.3, away)
    assert rig.svc.state is State.CLEAR and rig.outputs[-1][1] == CMD
    released = next(t for t, o, s in rig.outputs if t > turn and s is State.CLEAR)
    assert released - turn >= 1.0

    # the episode: logged per horizon, stop decision, with a snapshot of odometry and commands
    eps = rig.events(kind="collision")
    assert eps and {e["track_id"] for e in eps} == {7} and all(not e["open"] for e in eps)
    assert {e["decision"] for e in eps} == {"stop"}
    first = rig.svc.history.get(eps[0]["id"])
    snap = first["snapshot"]
    assert snap["window_s"] == 5.0 and len(snap["odom"]) > 10 and len(snap["commands"]) > 10
    assert snap["commands"][-1]["in"] == [0.3, 0.0, 0.0, 0.0, 0.0, 0.1]
    assert first["actual_distance_m"] == pytest.approx(2.95, abs=0.06)
    kinds = [(e["detail"].get("from"), e["detail"].get("to")) for e in rig.events(kind="transition")]
    assert kinds == [("starting", "clear"), ("clear", "stopped"), ("stopped", "holding"), ("holding", "clear")]
    s = rig.svc.history.summary()
    assert sum(r["count"] for r in s) == len(eps)


def test_stale_perception_faults_and_commands_go_to_zero(rig):
    rig.run(0.5)
    rig.frames = False
    _, out, state = rig.run(0.5)
    assert state is State.CLEAR                      # 0.5 s old is still within the timeout
    _, out, state = rig.run(0.05)
    assert state is State.FAULT and out == ZERO
    assert rig.svc.tick() == ZERO
    faults = rig.events(kind="fault")
    assert len(faults) == 1 and "perception stale" in faults[0]["reason"]
    assert faults[0]["detail"]["perception_age_s"] > 0.5
    # perception comes back -> holding -> clear after the hold
    rig.frames = True
    rig.run(0.1)
    assert rig.svc.state is State.HOLDING
    rig.run(1.1)
    assert rig.svc.state is State.CLEAR


def test_latched_fault_needs_reset(tmp_path):
    rig = Rig(tmp_path, latch_faults=True)
    try:
        rig.run(0.3)
        rig.frames = False
        rig.run(0.7)
        assert rig.svc.state is State.FAULT
        rig.frames = True
        rig.run(0.5)
        assert rig.svc.state is State.FAULT and rig.svc.status().latched
        assert rig.svc.reset() is True and rig.svc.state is State.HOLDING
        assert rig.events(kind="reset")[0]["detail"] == {"from": "fault", "accepted": True}
    finally:
        rig.svc.close()


def test_nan_command_is_zeroed_and_logged_once_per_run(rig):
    rig.run(0.5)
    bad = Command(0.3, 0.0, 0.0, 0.0, 0.0, math.nan)
    rig.run(0.2, cmd=bad)
    assert all(o == ZERO for _, o, _ in rig.outputs[-4:])
    _, out, _ = rig.run(0.05)
    assert out == CMD
    rig.run(0.05, cmd=Command(math.inf, 0, 0, 0, 0, 0))
    ev = rig.events(kind="command")
    assert len(ev) == 2 and ev[0]["detail"]["in"]["angular_z"] is None
    assert rig.svc.status().invalid_commands == 5


def test_commands_stop_arriving_tick_publishes_zero(rig):
    rig.run(0.5)
    assert rig.svc.tick() is None                     # commands are flowing: nothing to add
    rig.clock.t += 0.6
    assert rig.svc.tick() == ZERO


def test_status_tracks_and_policy_failure(rig):
    start = rig.clock.t
    rig.run(0.5, lambda t: [track(3, pos=(4.0, 1.0), stamp=t)])
    st = rig.svc.status()
    assert st.state == "clear" and st.decision.action is Action.CONTINUE and st.policy == "paper"
    assert st.decision_counts == {"continue": 5, "slow": 0, "stop": 0} and st.inputs_fresh is True
    assert st.inputs["camera"].rate_hz == pytest.approx(10.0)
    assert st.inputs["odom"].rate_hz == pytest.approx(20.0) and st.inputs["commands"].age_s == 0.0
    assert set(st.egomotion) == {"lvs_mps", "avs_radps"} and "decision_ms" in st.frame_timings_ms
    assert set(st.events) == {"writable", "queue_depth", "queue_size", "dropped", "written", "errors", "rejected",
                               "last_error"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.state = "stopped"  # a snapshot: nobody downstream can change what the next reader sees
    # GET /status's JSON: the same keys as ever, in the same order (the dashboard and README rely on it)
    body = status_json(st)
    assert list(body) == ["state", "state_since_s", "time_in_state_s", "robot", "latched", "policy", "decision",
                          "decision_counts", "inputs_fresh", "failure", "inputs", "egomotion", "frame_timings_ms",
                          "dropped_frames", "invalid_commands", "open_episodes", "last_transition", "events",
                          "recordings", "coverage"]
    assert body["decision"] == st.decision.as_dict() and body["inputs"]["camera"]["count"] == 5
    assert body["last_transition"]["to"] == "clear" and json.loads(json.dumps(body)) == body
    tr = rig.svc.tracks()
    assert tr[0]["id"] == 3 and tr[0]["forecast"]["track_id"] == 3 and len(tr[0]["forecast"]["predictions"]) == 3
    # an old frame is ignored and counted
    rig.svc.on_frame([], [], robot(), start)
    assert rig.svc.status().dropped_frames == 1

    class Broken:
        name = "broken"

        def candidates(self, *a):
            return []

        def decide(self, *a):
            raise ZeroDivisionError("bad maths")

    rig.svc._policy = Broken()
    rig.run(0.1)
    assert rig.svc.state is State.FAULT and "bad maths" in rig.svc.status().failure


def test_apply_config_is_atomic_and_logged(rig):
    rig.run(0.3)
    before = rig.svc.config()
    with pytest.raises(ConfigError, match="supervisor.resume_hold_s"):
        rig.svc.apply_config({"supervisor": {"resume_hold_s": -1}, "policy": {"kind": "ttc"}})
    assert rig.svc.config() is before and rig.svc.status().policy == "paper"
    with pytest.raises(ConfigError, match="events.path"):
        rig.svc.apply_config({"events": {"path": "/elsewhere.sqlite"}})
    new = rig.svc.apply_config({"policy": {"kind": "stop_circle"}, "supervisor": {"resume_hold_s": 2.0}})
    assert new.policy.kind == "stop_circle" and rig.svc.config() is new
    assert rig.svc.status().policy == "stop_circle" and rig.svc._machine.config.resume_hold_s == 2.0
    ev = rig.events(kind="config")
    assert len(ev) == 1 and ev[0]["detail"]["changed"]["policy.kind"] == {"from": "paper", "to": "stop_circle"}
    # the new policy acts: an object 0.85 m away, standing still, is inside the 1 m stop circle
    rig.run(0.2, lambda t: [track(1, pos=(0.6, 0.6), stamp=t)])
    assert rig.svc.state is State.STOPPED


def test_config_change_and_reset_are_on_record_when_they_return(rig):
    """An operator who PATCHes and then lists the events sees the change: no flush by the reader."""
    rig.run(0.3)
    rig.svc.apply_config({"supervisor": {"resume_hold_s": 1.4}})
    assert [e["kind"] for e in rig.svc.history.query(kind="config")] == ["config"]
    rig.svc.reset()
    assert [e["detail"]["accepted"] for e in rig.svc.history.query(kind="reset")] == [False]


def test_ttc_policy_slows_the_command_in_proportion(tmp_path):
    rig = Rig(tmp_path)
    try:
        rig.svc.apply_config({"policy": {"kind": "ttc"}})
        start = rig.clock.t
        far = lambda t: [track(2, pos=(3.5 - 1.0 * (t - start), 0.0), vel=(-1.0, 0.0), stamp=t)]
        _, out, state = rig.run(0.2, far)
        assert state is State.SLOWING
        scale = rig.svc.status().decision.speed_scale
        assert 0.2 <= scale < 1.0
        assert out.linear_x == pytest.approx(CMD.linear_x * scale) and out.angular_z == pytest.approx(0.1 * scale)
    finally:
        rig.svc.close()


def test_concurrent_inputs_are_safe(rig):
    import threading

    rig.run(0.2)
    errors = []

    def commands():
        try:
            for i in range(2000):
                out = rig.svc.on_command(CMD, rig.clock.t)
                assert abs(out.linear_x) <= CMD.linear_x
                rig.svc.status()
        except Exception as err:  # pragma: no cover - reported below
            errors.append(err)

    th = threading.Thread(target=commands)
    th.start()
    start = rig.clock.t
    rig.run(1.0, lambda t: [track(1, pos=(3.0 - (t - start), 0.0), vel=(-1.0, 0.0), stamp=t)])
    th.join(30)
    assert not th.is_alive() and errors == []


def test_status_carries_the_latest_robot_pose_and_time_in_state(rig):
    assert rig.svc.status().robot is None
    rig.svc.on_odom(OdomSample(rig.clock.t, 1.5, -0.5, 0.25, 0.4, 0.1))
    rig.clock.t += 2.0
    st = rig.svc.status()
    assert st.robot == {"stamp_s": 1000.0, "x": 1.5, "y": -0.5, "yaw": 0.25, "v_mps": 0.4, "w_radps": 0.1}
    assert st.time_in_state_s == pytest.approx(rig.clock.t - st.state_since_s)


def test_no_input_is_fresh_while_the_clock_reads_zero_as_under_sim_time_before_the_first_clock(tmp_path):
    """Under ``use_sim_time`` the node's clock reads 0 until the first /clock message. Odometry and frames
    stamped on the simulated timeline (1000 s) may come first: kept, but no evidence of freshness yet, so the
    service stays starting and passes nothing, then leaves starting on the simulated timeline once the clock
    runs (a clean-clone run of test_sim_time caught it in clear with since_s 0.0)."""
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}})
    clock = Clock()
    clock.t = 0.0
    svc = build_service(cfg, clock=clock)
    svc.start()
    try:
        for k in range(10):
            stamp = 1000.0 + 0.05 * k
            svc.on_odom(OdomSample(stamp, 0.0, 0.0, 0.0, 0.0, 0.0))
            svc.on_frame([], [], robot(v=0.0, stamp=stamp), stamp)
            assert svc.on_command(CMD, stamp) == ZERO
            svc.tick()
        assert svc.state is State.STARTING
        clock.t = 1000.5   # the first /clock: the inputs are 0.05 s old on it
        svc.on_odom(OdomSample(1000.5, 0.0, 0.0, 0.0, 0.0, 0.0))
        svc.on_frame([], [], robot(v=0.0, stamp=1000.5), 1000.5)
        svc.tick()
        assert svc.state is State.CLEAR and svc.on_command(CMD, 1000.5) == CMD
        assert 1000.0 <= svc.status().state_since_s <= 1000.5   # on the simulated timeline, not at 0
    finally:
        svc.close()

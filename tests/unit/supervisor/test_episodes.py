"""The event log's collision episodes agree with the policy that decided: one definition of a predicted
collision (``Policy.candidates``), so an object a policy cleared never opens an episode, for every policy.

Driven through the real service (supervisor/build.py) over a real SQLite log on an injected clock.
"""
import pytest

from perception.types import OdomSample
from policies.base import Action
from supervisor.build import build_service
from supervisor.config import Config, merge
from supervisor.episodes import firing
from supervisor.gate import Command
from testbed.decision_fakes import forecast, robot, track

T0 = 1000.0


def _run(tmp_path, policy: dict, tracks, r, threshold=0.5, frames=5):
    """``frames`` perception cycles of one scene at 10 Hz (odometry and commands beside them); returns the
    last decision, the collision episodes logged, and the policy's own candidates for the scene."""
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}, "recording": {"enabled": False},
                           "policy": policy})
    now = [T0]
    svc = build_service(cfg, clock=lambda: now[0])
    svc.start()
    try:
        fcs = [forecast(t, r, threshold=threshold) for t in tracks]
        for _ in range(frames):
            now[0] = round(now[0] + 0.1, 6)
            svc.on_odom(OdomSample(now[0], r.x, r.y, r.yaw, r.v_mps, r.w_radps))
            decision = svc.on_frame(tracks, fcs, r, now[0])
            svc.on_command(Command(0.3, 0.0, 0.0, 0.0, 0.0, 0.0), now[0])
        assert svc.events.flush()
        episodes = svc.history.query(kind="collision", limit=1000)
        candidates = svc._policy.candidates(tracks, fcs, r)
    finally:
        svc.close()
    logged = {(e["track_id"], e["horizon_s"]) for e in episodes}
    assert logged == {(tid, h) for tid, rows in firing(candidates, fcs).items() for h in rows}  # one definition
    return decision, episodes


def test_paper_rule_2_clears_a_person_walking_off_inside_the_alive_margin(tmp_path):
    # 0.6 m ahead (inside the 0.7 m alive margin: "collision now" by distance), walking off at 1 m/s and
    # farther than rule 2's 0.5 m: rule 2 clears it, so the log has no "collision now" either
    r = robot()
    decision, episodes = _run(tmp_path, {"kind": "paper"}, [track(pos=(0.6, 0.0), vel=(1.0, 0.0))], r,
                              threshold=0.7)
    assert decision.action is Action.CONTINUE and episodes == []


def test_paper_logs_what_it_stops_for(tmp_path):
    decision, episodes = _run(tmp_path, {"kind": "paper"}, [track(pos=(2.0, 0.0), vel=(-1.0, 0.0))], robot(v=0.5))
    assert decision.action is Action.STOP and {e["horizon_s"] for e in episodes} == {3.0}  # the CPA, 3 s row
    assert all(e["decision"] == "stop" for e in episodes)


def test_paper_without_closest_approach_logs_no_closest_approach(tmp_path):
    # head-on from 2 m: only the closest approach (0 m at 1.3 s) collides; the papers' rules alone ignore it
    decision, episodes = _run(tmp_path, {"kind": "paper", "paper": {"closest_approach": False}},
                              [track(pos=(2.0, 0.0), vel=(-1.0, 0.0))], robot(v=0.5))
    assert decision.action is Action.CONTINUE and episodes == []


def test_ttc_logs_no_episode_for_an_object_it_lets_pass(tmp_path):
    # approaching on a line 1 m beside the robot: no predicted collision, so nothing to slow for or log
    decision, episodes = _run(tmp_path, {"kind": "ttc"}, [track(pos=(4.0, 1.0), vel=(-0.5, 0.0))], robot())
    assert decision.action is Action.CONTINUE and episodes == []
    decision, episodes = _run(tmp_path / "head_on", {"kind": "ttc"}, [track(pos=(1.5, 0.0), vel=(-1.0, 0.0))],
                              robot())
    assert decision.action is Action.SLOW and episodes


def test_ttc_logs_a_collision_beyond_its_slow_band_with_the_continue_it_got(tmp_path):
    # a collision predicted at 5 s is weighed and found far enough (slow band 4 s): on record, as a continue
    decision, episodes = _run(tmp_path, {"kind": "ttc"}, [track(pos=(5.3, 0.0), vel=(-1.0, 0.0))], robot())
    assert decision.action is Action.CONTINUE
    assert {e["horizon_s"] for e in episodes} == {5.0} and all(e["decision"] == "continue" for e in episodes)


def test_stop_circle_logs_only_what_is_inside_its_circle(tmp_path):
    # on a collision course in 1 s but 1.4 m away: outside the 1 m circle, so the circle does not stop, and
    # its log has no predicted collision it never weighed
    decision, episodes = _run(tmp_path, {"kind": "stop_circle"}, [track(pos=(1.4, 0.0), vel=(-1.0, 0.0))],
                              robot())
    assert decision.action is Action.CONTINUE and episodes == []
    decision, episodes = _run(tmp_path / "inside", {"kind": "stop_circle"}, [track(pos=(0.8, 0.0))], robot())
    assert decision.action is Action.STOP and [(e["horizon_s"], e["decision"]) for e in episodes] == [(0.0, "stop")]


def test_no_policy_logs_no_episode(tmp_path):
    decision, episodes = _run(tmp_path, {"kind": "none"}, [track(pos=(0.3, 0.0), vel=(-1.0, 0.0))], robot())
    assert decision.action is Action.CONTINUE and episodes == []


@pytest.mark.parametrize("name", ["paper", "ttc"])
def test_a_forecast_without_its_track_still_opens_an_episode(tmp_path, name):
    """A forecast whose track was dropped this frame is still a predicted collision for the predicting policies."""
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}, "recording": {"enabled": False},
                           "policy": {"kind": name}})
    svc = build_service(cfg, clock=lambda: T0)
    svc.start()
    try:
        r = robot(stamp=T0)
        t = track(pos=(1.0, 0.0), vel=(-1.0, 0.0))
        svc.on_odom(OdomSample(T0, 0.0, 0.0, 0.0, 0.0, 0.0))
        svc.on_frame([], [forecast(t, r)], r, T0)
        assert svc.events.flush()
        episodes = svc.history.query(kind="collision", limit=100)
    finally:
        svc.close()
    assert episodes and all(e["class_name"] == "unknown" and e["horizon_s"] > 0.0 for e in episodes)


def test_paper_logs_a_still_object_only_within_its_still_reach(tmp_path):
    # a chair 2.45 m ahead of a robot at 0.5 m/s meets it at 5 s only: the papers' 5 s reach stops and logs
    # it; the default 3 s reach for a still object neither stops nor logs; a walker is logged at 5 s either way
    chair = [track(pos=(2.45, 0.0), cls="chair")]
    decision, episodes = _run(tmp_path / "five", {"kind": "paper", "paper": {"still_horizon_s": 5.0}}, chair,
                              robot(v=0.5))
    assert decision.action is Action.STOP and {e["horizon_s"] for e in episodes} >= {5.0}
    decision, episodes = _run(tmp_path / "three", {"kind": "paper", "paper": {"still_horizon_s": 3.0}}, chair,
                              robot(v=0.5))
    assert decision.action is Action.CONTINUE and episodes == []
    decision, episodes = _run(tmp_path / "walker", {"kind": "paper", "paper": {"still_horizon_s": 3.0}},
                              [track(pos=(4.95, 0.0), vel=(-0.5, 0.0))], robot(v=0.5))
    assert decision.action is Action.STOP and 5.0 in {e["horizon_s"] for e in episodes}

"""Scenarios do what they are built to show; actors walk on time; trajectory replay places and times."""
import math
import os
from pathlib import Path

import numpy as np
import pytest

from sim.bench import metrics
from sim.bench.baselines import PassThrough, StopCircle
from sim.runner import RunConfig, run
from sim.world import scenarios
from sim.world.actors import PathActor, walk
from sim.world.trajectories import Placement, heading_at, load_trajectories, place_crossing, replay_actor


@pytest.mark.parametrize("name", sorted({**scenarios.SCENARIOS, **scenarios.EXTRA}))
def test_pass_through_collides_exactly_where_the_scenario_is_built_to(name):
    sc = scenarios.get(name)
    m = metrics.summarize(run(sc, PassThrough(), RunConfig(seed=4)))
    assert (m.collisions > 0) == sc.collides_unsupervised, (name, m)
    assert m.time_to_finish_s is not None and m.stop_count == 0 and m.overspeed_steps == 0


@pytest.mark.parametrize("name", ["head_on", "turning_person", "crossing_collide"])
def test_a_stop_circle_avoids_the_collision(name):
    log = run(scenarios.get(name), StopCircle(radius_m=1.5), RunConfig(seed=4))
    m = metrics.summarize(log)
    assert m.collisions == 0 and m.stop_count >= 1 and m.overspeed_steps == 0
    assert m.reaction_times_s and m.missed_reactions == 0


def test_stop_circle_stops_for_nothing_beside_the_path():
    m = metrics.summarize(run(scenarios.get("standing_near_path"), StopCircle(radius_m=1.0), RunConfig(seed=4)))
    assert m.collisions == 0 and m.stop_count >= 1 and m.unnecessary_stops == m.stop_count


def test_a_run_is_reproducible_from_its_seed():
    sc = scenarios.get("side_by_side")
    a, b = (run(sc, StopCircle(1.5), RunConfig(seed=7)) for _ in range(2))
    c = run(sc, StopCircle(1.5), RunConfig(seed=8))
    assert np.array_equal(a.robot, b.robot) and np.array_equal(a.odom, b.odom) and a.state == b.state
    assert np.array_equal(a.frame_tokens, b.frame_tokens)
    assert not np.array_equal(a.odom, c.odom)


def test_the_office_loop_holds_each_kind_of_actor_on_its_leg():
    sc = scenarios.get("office_loop")
    assert sc.route.length_m == pytest.approx(36.0)
    names = {a.name for a in sc.actors}
    assert {"chair", "walker", "crosser", "bystander", "turner", "pair_a", "pair_b"} == names
    log = run(sc, PassThrough(), RunConfig(seed=0))
    hit = {c.actor for c in metrics.collisions(log)}
    assert hit == {"walker", "turner"}


def test_crossing_ahead_is_never_a_collision_course():
    log = run(scenarios.get("crossing_ahead"), PassThrough(), RunConfig(seed=0))
    assert not metrics.collision_course(log, 5.0, "true").any()
    assert metrics.min_separation(log)[0] > 0.5


def test_the_blind_crossing_stays_outside_the_field_of_view():
    """A 1.2 m/s perpendicular crosser on a collision course with a 0.5 m/s robot is 67 deg off its heading."""
    log = run(scenarios.get("crossing_blind"), PassThrough(), RunConfig(seed=0))
    rel = log.actor_pos[:, 0] - log.robot[:, :2]
    bearing = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]) - log.robot[:, 2])
    present = ~np.isnan(bearing) & (np.hypot(*rel.T) > 0.6)
    assert np.all(np.abs(bearing[present]) > 43.5)


def test_every_scenario_has_a_description_and_unique_actor_names():
    for name in scenarios.SCENARIOS:
        sc = scenarios.get(name)
        assert sc.name == name and sc.description
        assert len({a.name for a in sc.actors}) == len(sc.actors)
    with pytest.raises(ValueError, match="unknown scenario"):
        scenarios.get("nope")


def test_schedule_matches_an_unsupervised_run():
    sc = scenarios.get("side_by_side")
    sched = scenarios.schedule(sc.route)
    log = run(sc, PassThrough(), RunConfig(seed=0))
    t = sched.time_at_s(5.0)
    i = int(round(t / log.dt_s))
    assert log.robot[i, 0] == pytest.approx(5.0, abs=0.01)
    assert sched.finish_s == pytest.approx(log.finished_t_s, abs=0.02)


def test_walk_keyframes_keep_speed_wait_and_round_corners():
    kf = walk((0.0, 0.0), 2.0, [(3.0, 0.0, 1.5), ("wait", 1.0), (3.0, 2.0, 1.0)])
    assert kf[0].tolist() == [2.0, 0.0, 0.0]
    assert kf[1].tolist() == pytest.approx([4.0, 3.0, 0.0])
    assert kf[2].tolist() == pytest.approx([5.0, 3.0, 0.0])
    assert kf[-1].tolist() == pytest.approx([7.0, 3.0, 2.0])
    a = PathActor("p", "person", kf)
    assert a.state_at(1.9) is None and a.state_at(7.1) is None
    assert a.state_at(4.5).velocity == (0.0, 0.0)
    assert a.state_at(3.0).position == pytest.approx((1.5, 0.0))
    rounded = PathActor("q", "person", walk((0.0, 0.0), 0.0, [(3.0, 0.0, 1.0), (3.0, 3.0, 1.0)], corner_radius_m=0.5))
    speeds = [rounded.state_at(t).speed_mps for t in np.linspace(0.0, rounded.t_end_s - 1e-6, 200)]
    assert np.allclose(speeds, 1.0, atol=1e-6)
    heading_change = [math.degrees(math.atan2(*rounded.state_at(t).velocity[::-1])) for t in (2.6, 2.85, 3.1)]
    assert 0 < heading_change[1] < 90  # turning through the corner, not on the spot


def test_bad_keyframes_are_rejected():
    with pytest.raises(ValueError):
        PathActor("p", "person", np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    with pytest.raises(ValueError):
        walk((0.0, 0.0), 0.0, [(1.0, 0.0, 0.0)])


# -- trajectory replay (SPEC 9.1 form) ---------------------------------------------------------------

def _write_file(path: Path) -> Path:
    """Ped 1 walks +x at 1 m/s from (0, 0); ped 2 stands at (5, 5); 10 Hz frames, ped 1 every 4th frame."""
    lines = ["# frame ped x y"]
    for f in range(0, 101, 4):
        lines.append(f"{f}\t1\t{f / 10:.3f}\t0.0")
    for f in range(0, 41, 4):
        lines.append(f"{f} 2 5.0 5.0")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_load_trajectories_times_and_errors(tmp_path):
    tracks = load_trajectories(_write_file(tmp_path / "t.txt"), frame_rate_hz=10.0)
    assert sorted(tracks) == [1, 2]
    assert tracks[1][0].tolist() == [0.0, 0.0, 0.0]
    assert tracks[1][-1].tolist() == pytest.approx([10.0, 10.0, 0.0])
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2\n")
    with pytest.raises(ValueError, match="bad.txt:1"):
        load_trajectories(bad, 10.0)
    bad.write_text("0 1 x 2\n")
    with pytest.raises(ValueError, match="not numbers"):
        load_trajectories(bad, 10.0)
    with pytest.raises(ValueError):
        load_trajectories(_write_file(tmp_path / "t.txt"), frame_rate_hz=0.0)


def test_placement_rotates_translates_and_shifts_time(tmp_path):
    track = load_trajectories(_write_file(tmp_path / "t.txt"), 10.0)[1]
    actor = replay_actor("p", track, Placement(math.pi / 2, (3.0, -1.0), 20.0))
    assert actor.state_at(19.9) is None and actor.state_at(30.1) is None
    s = actor.state_at(22.5)  # file time 2.5 s -> file (2.5, 0) -> rotated (0, 2.5) -> (3, 1.5)
    assert s.position == pytest.approx((3.0, 1.5))
    assert s.velocity == pytest.approx((0.0, 1.0))


def test_place_crossing_puts_the_anchor_on_the_point_at_the_time_and_heading(tmp_path):
    track = load_trajectories(_write_file(tmp_path / "t.txt"), 10.0)[1]
    pl = place_crossing(track, (6.0, 2.0), 15.0, heading_rad=-math.pi / 2)
    actor = replay_actor("p", track, pl)
    s = actor.state_at(15.0)
    assert s.position == pytest.approx((6.0, 2.0))
    assert math.atan2(s.velocity[1], s.velocity[0]) == pytest.approx(-math.pi / 2)
    assert heading_at(pl.apply(track), len(track) // 2) == pytest.approx(-math.pi / 2)
    standing = load_trajectories(_write_file(tmp_path / "t.txt"), 10.0)[2]
    with pytest.raises(ValueError, match="does not move"):
        place_crossing(standing, (0.0, 0.0), 0.0, 0.0)


@pytest.mark.parametrize("lead_s, collides", [(0.0, True), (4.0, False)])
def test_replayed_pedestrian_crosses_the_route(tmp_path, lead_s, collides):
    sc = scenarios.replay_crossing(_write_file(tmp_path / "t.txt"), 10.0, ped_id=1, at_s=6.0, lead_s=lead_s)
    assert sc.collides_unsupervised == collides
    m = metrics.summarize(run(sc, PassThrough(), RunConfig(seed=0)))
    assert (m.collisions > 0) == collides


UCY = os.environ.get("DEEPSPATIAL_UCY_DIR")


@pytest.mark.skipif(not UCY, reason="DEEPSPATIAL_UCY_DIR is not set (the UCY files are in ../shared/data/ucy)")
def test_real_ucy_pedestrian_replayed_across_the_route():
    path = Path(UCY) / "students001.txt"
    tracks = load_trajectories(path, 25.0)
    assert len(tracks) > 100
    sc = scenarios.replay_crossing(path, 25.0, at_s=6.0)
    log = run(sc, PassThrough(), RunConfig(seed=0))
    assert sc.collides_unsupervised and metrics.summarize(log).collisions >= 1
    i = int(np.nanargmin(metrics.centre_distances(log)[:, 0]))
    assert log.robot[i, 0] == pytest.approx(6.0, abs=0.6)
    ahead = scenarios.replay_crossing(path, 25.0, at_s=6.0, lead_s=4.0)
    assert not ahead.collides_unsupervised


def test_deepspatial_sim_prints_the_metrics_and_writes_the_log(tmp_path, capsys):
    import json

    from deepspatial.cli import main
    from sim.runlog import RunLog

    assert main(["sim", "--scenario", "head_on", "--supervisor", "circle", "--radius", "1.5", "--seed", "4",
                 "--log", str(tmp_path / "run.json")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "head_on" and out["collisions"] == 0 and out["stop_count"] >= 1
    assert out["supervisor"] == "circle"
    assert RunLog.load(tmp_path / "run.json").steps > 1000
    assert main(["sim", "--scenario", "nope"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["sim", "--scenario", "head_on", "--supervisor", "circle", "--radius", "-1"]) == 2
    err = capsys.readouterr().err
    assert "radius" in err and len(err.strip().splitlines()) == 1
    assert main(["sim", "--list"]) == 0
    assert "head_on" in capsys.readouterr().out

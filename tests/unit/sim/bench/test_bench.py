"""`deepspatial bench` (docs/bench.md): each scenario through the bench's own run path, the aggregates and
targets, and the command end to end (tables, bench.json, bench.png) on a small suite."""
import json

import pytest

from sim.bench import suite
from sim.world import scenarios
from deepspatial import cli
from supervisor.config import Config


@pytest.fixture(scope="module")
def base():
    return Config()


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_the_default_policy_passes_every_scenario_the_baseline_collides_where_built_to(name, base, tmp_path):
    """The default stack never collides, finishes the route and never exceeds the request; without a
    supervisor the robot collides exactly in the scenarios built for it (same seed, same bench path)."""
    sc = scenarios.get(name)
    default = suite.run_one(name, "default", 1, base, tmp_path)
    assert default["collisions"] == 0, default
    assert default["time_to_finish_s"] is not None and default["overspeed_steps"] == 0
    none = suite.run_one(name, "none", 1, base, tmp_path)
    assert (none["collisions"] > 0) == sc.collides_unsupervised, none
    if sc.collides_unsupervised:  # the default avoided it by stopping, and logged the predicted collision
        assert default["stop_count"] >= 1 and default["events"] >= 1


def test_each_policy_is_a_config_of_the_same_stack(base):
    """(The sweep in the CLI test below runs the stop circle at 0.6 m, which collides, and 1.5 m, which does not.)"""
    assert suite.policy_config(base, "none") is None
    circle = suite.policy_config(base, "stop_circle", radius_m=0.6)
    assert circle.policy.kind == "stop_circle" and circle.policy.stop_circle.radius_m == 0.6
    assert circle.tracker == base.tracker and circle.prediction == base.prediction
    paper = suite.policy_config(base, "paper")
    assert (paper.tracker.kind, paper.prediction.kind, paper.policy.kind) == ("paper", "paper", "paper")
    # the papers' method only: their horizons (no closest approach of ours), one 0.5 m threshold for all
    assert paper.policy.paper.closest_approach is False
    assert paper.collision.alive_threshold_m == paper.collision.threshold_m == 0.5
    assert not paper.collision.class_thresholds_m
    # the hybrid is named as one and carries our two additions
    hybrid = suite.policy_config(base, "paper_hybrid")
    assert (hybrid.tracker.kind, hybrid.prediction.kind, hybrid.policy.kind) == ("paper", "paper", "paper")
    assert hybrid.policy.paper.closest_approach is True and hybrid.collision.alive_threshold_m == 0.7
    assert suite.POLICIES["paper_hybrid"][0] == "paper hybrid" and suite.POLICIES["paper"][0] == "paper"


def _run(scenario, seed, **kw):
    r = {"scenario": scenario, "seed": seed, "collisions": 0, "min_clearance_m": 1.0, "stop_count": 0,
         "stopped_time_s": 0.0, "unnecessary_stops": 0, "reaction_times_s": [], "seen_reaction_times_s": [],
         "no_return_reaction_times_s": [], "pre_empted_margins_s": [], "no_return_missed": 0,
         "missed_reactions": 0, "time_to_finish_s": 30.0, "duration_s": 30.0, "overspeed_steps": 0, "events": 0}
    r.update(kw)
    return r


def test_aggregate_pools_reactions_and_counts_an_unfinished_run_at_its_duration():
    t = suite.aggregate([_run("a", 0, reaction_times_s=[0.1, 0.3]), _run("a", 1, reaction_times_s=[0.2]),
                         _run("b", 0, time_to_finish_s=None, duration_s=60.0, collisions=2, unnecessary_stops=1)])
    assert t["median_reaction_s"] == pytest.approx(0.2) and t["reactions"] == 3
    assert t["route_time_s"] == pytest.approx(30.0 + 60.0) and t["unfinished"] == 1
    assert t["collisions"] == 2 and t["colliding_scenarios"] == ["b"] and t["unnecessary_stops"] == 1
    assert t["median_no_return_reaction_s"] is None and t["no_return_reached"] == 0


def test_aggregate_pools_reached_and_pre_empted_no_return_reactions():
    t = suite.aggregate([_run("a", 0, no_return_reaction_times_s=[-0.2, 0.4], no_return_missed=1),
                         _run("a", 1, pre_empted_margins_s=[-1.5, -0.9, -0.7])])
    assert t["median_no_return_reaction_s"] == pytest.approx(-0.7)   # of -1.5, -0.9, -0.7, -0.2, 0.4
    assert (t["no_return_pre_empted"], t["no_return_stopped_first"], t["no_return_reached"],
            t["no_return_missed"]) == (3, 1, 2, 1)


def test_targets_say_met_and_not_met():
    none = suite.aggregate([_run("a", 0, time_to_finish_s=40.0)])
    good = suite.aggregate([_run("a", 0, time_to_finish_s=48.0, reaction_times_s=[0.1], seen_reaction_times_s=[0.1],
                                 pre_empted_margins_s=[-1.0])])
    slow = suite.aggregate([_run("a", 0, time_to_finish_s=51.0, collisions=1, unnecessary_stops=3,
                                 reaction_times_s=[0.5], seen_reaction_times_s=[0.1],
                                 no_return_reaction_times_s=[0.3])])
    tuned = {**suite.aggregate([_run("a", 0, unnecessary_stops=2)]), "radius_m": 1.2}
    by = {"none": none, "default": good, "paper": slow}
    assert [t["met"] for t in suite.targets(by, tuned, 0.117, "default")] == [True] * 6
    assert [t["met"] for t in suite.targets(by, tuned, 0.117, "paper")] == [False, False, False, False, True, False]
    assert suite.targets(by, None, 0.117, "default")[1]["met"] is None  # no collision-free radius in the grid


def test_bad_bench_settings_are_refused():
    with pytest.raises(ValueError, match="unknown scenario"):
        suite.BenchConfig(scenarios=("nope",))
    with pytest.raises(ValueError):
        suite.BenchConfig(seeds=0)
    assert cli.main(["bench", "--scenarios", "nope"]) == 2


def test_deepspatial_bench_prints_the_tables_and_writes_json_and_png(tmp_path, capsys, monkeypatch):
    """Without --out it writes into a new runs/bench-<time>/ and says so; the terminal summary fits 100 columns,
    every table is in bench.md, and each policy has one name in all of them."""
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["bench", "--scenarios", "head_on", "--seeds", "1", "--radii", "0.6,1.5", "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    (folder,) = (tmp_path / "runs").glob("bench-*")
    assert f"wrote runs/{folder.name}/: bench.json, bench.md, bench.png" in out
    assert max(len(line) for line in out.splitlines()) <= 100, out
    for text in ("no supervisor", "stop circle", "tuned circle r = 1.5 m", "paper hybrid", "default",
                 "targets, default:"):
        assert text in out
    full = (folder / "bench.md").read_text()
    for text in ("Suite totals", "Targets", "zero collisions while moving", "in-view onset", "no-return onset",
                 "median reaction, no-return onset (s)", "| tuned circle |", "| paper hybrid |"):
        assert text in full
    names = {"none": "no supervisor", "stop_circle": "stop circle", "stop_circle_tuned": "tuned circle",
             "paper": "paper", "paper_hybrid": "paper hybrid", "default": "default"}
    for retired in ("papers' method only", "hybrid:", "SPEC"):
        assert retired not in out and retired not in full
    result = json.loads((folder / "bench.json").read_text())
    assert result["policies"] == names
    assert result["tuned_circle"]["radius_m"] == 1.5
    assert [t["collision"] is not None for t in result["tuned_circle"]["tried"]] == [True, False]  # 0.6 m too late
    assert {r["radius_m"] for r in result["runs"] if r["policy"] == "stop_circle_tuned"} == {1.5}
    assert result["by_policy"]["none"]["collisions"] >= 1 and result["by_policy"]["default"]["collisions"] == 0
    # Without a supervisor every point of no return goes unanswered; the default stops before reaching one.
    none, default = result["by_policy"]["none"], result["by_policy"]["default"]
    assert none["no_return_missed"] >= 1 and none["median_no_return_reaction_s"] is None
    assert default["no_return_missed"] == 0 and default["median_no_return_reaction_s"] < 0
    assert {r["policy"] for r in result["runs"]} == {"none", "stop_circle", "paper", "paper_hybrid", "default",
                                                      "stop_circle_tuned"}
    # every suite scenario once more with a rear camera too: one row per scenario, in the targets and bench.md
    (two,) = result["two_cameras"]["totals"]
    assert (two["scenario"], two["cameras"], two["runs"], two["collisions"]) == ("head_on", 2, 1, 0)
    assert result["targets"]["default"][-1] == {"target": "zero collisions with a rear camera too (every suite "
                                                "scenario)", "value": 0, "bound": 0, "met": True}
    assert "Every scenario with a rear camera too" in full and "| head_on | front + rear | 1 | 0 |" in full
    assert "default with a rear camera too, every suite scenario: 0 collision(s)" in out
    assert (folder / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""The safety benchmark (docs/bench.md): the scenario suite x seeds x policies, at simulated time.

Policies (``POLICIES``): ``none`` (no supervisor: the base gets the navigator's command), ``stop_circle``
(Nav2 Collision Monitor's stop zone, radius ``policy.stop_circle.radius_m``), ``paper`` (the papers' method
only: their tracker, eq. 9 predictor and rules at 1/3/5 s with one 0.5 m threshold for every class),
``paper_hybrid`` (the same plus two of ours: the closest-approach check and the 0.7 m alive margin) and
``default`` (the configuration as loaded: Kalman tracker, adaptive
predictor, paper rules). Every supervised policy runs through the same real stack (``sim.stack``: egomotion,
tracker, predictor, policy, state machine, gate, SQLite event log) on the token sensor; only the config differs.

Also "the distance-only circle tuned to the same zero-collision result": the smallest radius of a grid at
which the stop circle has no collision over the whole suite and every seed (``tune_circle``).
The metrics are ``sim.bench.metrics``; this module only runs, aggregates and reports them.
"""
from __future__ import annotations

import dataclasses
import json
import math
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

from perception.codec import json_safe
from sim.bench import metrics
from sim.bench.baselines import PassThrough
from sim.bench.policies import DISPLAY_NAMES, POLICIES
from sim.runlog import RunLog
from sim.runner import RunConfig, run
from sim.stack import StackSupervisor
from sim.world import scenarios
from sim.sensors.token_sensor import CameraMount
from supervisor.config import Config, load, merge, validate


#: The scenarios of ``--quick``: the two built to collide, one crossing ahead, the static objects.
QUICK_SCENARIOS = ("head_on", "turning_person", "crossing_ahead", "static_objects")
#: Stop-circle radii tried by the tuning sweep (m), ascending.
DEFAULT_RADII_M = tuple(round(0.6 + 0.1 * i, 2) for i in range(20))
#: Where no camera sees: run with one camera and with two (``coverage_rows``).
COVERAGE_SCENARIOS = tuple(scenarios.COVERAGE)
#: The route-time target: at most this much longer than without a supervisor.
ROUTE_TIME_MARGIN = 0.25

Progress = Callable[[str], None]


@dataclass(frozen=True)
class BenchConfig:
    scenarios: tuple[str, ...] = tuple(scenarios.SCENARIOS)
    seeds: int = 3
    radii_m: tuple[float, ...] = DEFAULT_RADII_M
    sweep: bool = True
    run: RunConfig = RunConfig()
    #: where no camera sees: run with the default policy, one camera and two (``coverage_rows``)
    coverage: tuple[str, ...] = COVERAGE_SCENARIOS
    #: every suite scenario once more with the default and a rear camera too (``coverage_rows``, two cameras)
    two_cameras: bool = True

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise ValueError(f"seeds must be at least 1, got {self.seeds}")
        if not self.scenarios:
            raise ValueError("at least one scenario is needed")
        for name in self.scenarios:
            scenarios.get(name)  # ValueError naming the known ones
        if any(not (math.isfinite(r) and r > 0) for r in self.radii_m):
            raise ValueError("stop circle radii must be positive")

    @property
    def reaction_budget_s(self) -> float:
        """One camera frame + the detector latency: the reaction-time target."""
        return 1.0 / self.run.camera_hz + self.run.latency_s


def policy_config(base: Config, policy: str, radius_m: Optional[float] = None) -> Optional[Config]:
    """The stack config of ``policy`` over ``base`` (None for ``none``: no supervisor at all)."""
    _, patch = POLICIES[policy]
    if patch is None:
        return None
    # no episode recordings: the bench scores decisions, and a writer racing simulated time only drops them
    cfg = merge(base, {**patch, "recording": {"enabled": False}})
    if radius_m is not None:
        cfg = merge(cfg, {"policy": {"stop_circle": {"radius_m": float(radius_m)}}})
    return cfg


def with_rear_camera(base: Config) -> Config:
    """``base`` with two cameras: its one camera as ``front`` and the same camera facing back as ``rear``
    (``CameraMount.facing_back``), on topics of their own."""
    data = base.model_dump(exclude_unset=True)
    front = {**base.camera.model_dump(), **{k: getattr(base.ros, k) for k in _CAMERA_TOPICS}}
    back = CameraMount.from_config(base.camera).facing_back()
    rear = {**front, "translation_m": list(back.translation_m), "rpy_rad": list(back.rpy_rad),
            **{k: f"rear/{k}" for k in _CAMERA_TOPICS}}
    data.pop("camera", None)
    data["ros"] = {k: v for k, v in data.get("ros", {}).items() if k not in _CAMERA_TOPICS}
    return validate({**data, "cameras": {"front": front, "rear": rear}})


_CAMERA_TOPICS = ("color_topic", "depth_topic", "camera_info_topic")


def run_one(scenario: str, policy: str, seed: int, base: Config, tmp_dir: Path, run_config: RunConfig = RunConfig(),
            radius_m: Optional[float] = None) -> dict:
    """One run: its SPEC 9.3 metrics as a dict, plus policy, radius, logged collision episodes and wall time."""
    sc = scenarios.get(scenario)
    cfg = policy_config(base, policy, radius_m)
    t0 = time.perf_counter()
    events = None
    if cfg is None:
        log = run(sc, PassThrough(), dataclasses.replace(run_config, seed=seed))
    else:
        db = tmp_dir / f"{policy}_{radius_m or 'cfg'}_{scenario}_{seed}.sqlite"
        log, events = run_stack(sc, cfg, db, dataclasses.replace(run_config, seed=seed))
    out = metrics.summarize(log, decel_mps2=sc.limits.max_decel_mps2).as_dict()
    out.update(policy=policy, seed=seed, events=events, wall_s=time.perf_counter() - t0,
               radius_m=(cfg.policy.stop_circle.radius_m if cfg is not None and cfg.policy.kind == "stop_circle"
                         else None), duration_s=float(log.t_s[-1]))
    return out


def coverage_row(scenario: str, cameras: int, seed: int, base: Config, tmp_dir: Path,
                 run_config: RunConfig = RunConfig()) -> dict:
    """One run of a coverage scenario with the default policy and ``cameras`` (1: the front one; 2: and the
    same facing back; 0: no supervisor): collisions, the fastest contact, the unseen-ground events."""
    sc = scenarios.get(scenario)
    run_config = dataclasses.replace(run_config, seed=seed)
    t0, events, unseen = time.perf_counter(), None, None
    if cameras == 0:
        log = run(sc, PassThrough(), run_config)
    else:
        cfg = policy_config(base if cameras == 1 else with_rear_camera(base), "default")
        log, events, unseen = _run_stack(sc, cfg, tmp_dir / f"coverage_{cameras}_{scenario}_{seed}.sqlite", run_config)
    contacts = metrics.collisions(log)
    unnecessary = metrics.summarize(log, decel_mps2=sc.limits.max_decel_mps2).unnecessary_stops
    return {"scenario": scenario, "cameras": cameras, "seed": seed, "collisions": len(contacts),
            "unnecessary_stops": unnecessary,
            "contact_speed_mps": max((c.robot_speed_mps for c in contacts), default=None),
            "max_speed_mps": float(abs(log.robot[:, 3]).max()), "unseen_events": unseen, "events": events,
            "min_clearance_m": metrics.min_separation(log)[0], "wall_s": time.perf_counter() - t0}


def coverage_rows(names: Sequence[str], seeds: int, base: Config, tmp_dir: Path, run_config: RunConfig = RunConfig(),
                  progress: Progress = lambda s: None, cameras_tried: Sequence[int] = (0, 1, 2)) -> list[dict]:
    """Every scenario of ``names`` x camera count (0: no supervisor, 1: front, 2: front and rear) x seed."""
    out = []
    for name in names:
        for cameras in cameras_tried:
            for seed in range(seeds):
                r = coverage_row(name, cameras, seed, base, tmp_dir, run_config)
                out.append(r)
                progress(f"[coverage] {name:28s} {cameras} camera(s) seed {seed}: {r['collisions']} collision(s)"
                         + (f" at {r['contact_speed_mps']:.2f} m/s" if r["collisions"] else "")
                         + f" ({r['wall_s']:.1f} s)")
    return out


def coverage_totals(rows: Sequence[dict]) -> list[dict]:
    """Per scenario and camera count, over the seeds: collisions, fastest contact, unseen-ground events."""
    keys = sorted({(r["scenario"], r["cameras"]) for r in rows}, key=lambda k: (list(scenarios.COVERAGE).index(k[0])
                                                                               if k[0] in scenarios.COVERAGE else 99, k))
    out = []
    for name, cams in keys:
        rs = [r for r in rows if (r["scenario"], r["cameras"]) == (name, cams)]
        speeds = [r["contact_speed_mps"] for r in rs if r["contact_speed_mps"] is not None]
        out.append({"scenario": name, "cameras": cams, "runs": len(rs), "collisions": sum(r["collisions"] for r in rs),
                    "unnecessary_stops": sum(r["unnecessary_stops"] for r in rs),
                    "max_contact_speed_mps": max(speeds, default=None),
                    "min_clearance_m": min(r["min_clearance_m"] for r in rs),
                    "unseen_events": None if cams == 0 else sum(r["unseen_events"] or 0 for r in rs)})
    return out


def run_stack(sc: scenarios.Scenario, cfg: Config, db: Path, run_config: RunConfig) -> tuple[RunLog, int]:
    """``sc`` through the real stack configured by ``cfg`` (its event log at ``db``; the camera mount is the
    config's, and a second camera's the run's rear camera): the run's log and how many collision episodes it
    logged."""
    log, episodes, _ = _run_stack(sc, cfg, db, run_config)
    return log, episodes


def _run_stack(sc: scenarios.Scenario, cfg: Config, db: Path, run_config: RunConfig) -> tuple[RunLog, int, int]:
    """``run_stack``, and the number of unseen-ground events logged."""
    sup = StackSupervisor(cfg, db)
    rear = sup.rear_name()   # a second camera in the config: the run's rear camera is that one
    try:
        log = run(sc, sup, dataclasses.replace(run_config, mount=sup.mount(), rear_name=rear or "rear",
                                               rear_mount=sup.mount(rear) if rear else None))
    finally:
        sup.close()
    return (log, len(sup.history.query(kind="collision", limit=10000)),
            len(sup.history.query(kind="unseen_ground", limit=10000)))


def _median(xs: Sequence[float]) -> Optional[float]:
    return float(statistics.median(xs)) if xs else None


def aggregate(runs: Sequence[dict]) -> dict:
    """Totals over a set of runs (one policy): counts summed, times pooled, route time per scenario."""
    by_sc: dict[str, list[dict]] = {}
    for r in runs:
        by_sc.setdefault(r["scenario"], []).append(r)
    reaction = [t for r in runs for t in r["reaction_times_s"]]
    seen = [t for r in runs for t in r["seen_reaction_times_s"]]
    reached = [t for r in runs for t in r["no_return_reaction_times_s"]]
    pre_empted = [t for r in runs for t in r["pre_empted_margins_s"]]
    unfinished = sum(r["time_to_finish_s"] is None for r in runs)
    # Route time: the mean finishing time per scenario, summed; an unfinished run counts its whole duration.
    route = sum(statistics.fmean(r["time_to_finish_s"] if r["time_to_finish_s"] is not None else r["duration_s"]
                                 for r in rs) for rs in by_sc.values())
    return {
        "runs": len(runs),
        "collisions": sum(r["collisions"] for r in runs),
        "min_clearance_m": min(r["min_clearance_m"] for r in runs),
        "stops": sum(r["stop_count"] for r in runs),
        "stopped_time_s": sum(r["stopped_time_s"] for r in runs),
        "unnecessary_stops": sum(r["unnecessary_stops"] for r in runs),
        "median_reaction_s": _median(reaction),
        "median_seen_reaction_s": _median(seen),
        # Against the point of no return: episodes that reached it (first zero - onset, <= 0 if the stop was
        # already in effect) pooled with stops that pre-empted it (first zero - counterfactual onset, <= 0).
        "median_no_return_reaction_s": _median(reached + pre_empted),
        "no_return_reached": len(reached),
        "no_return_stopped_first": sum(t <= 0 for t in reached),
        "no_return_pre_empted": len(pre_empted),
        "no_return_missed": sum(r["no_return_missed"] for r in runs),
        "reactions": len(reaction),
        "missed_reactions": sum(r["missed_reactions"] for r in runs),
        "route_time_s": route,
        "unfinished": unfinished,
        "overspeed_steps": sum(r["overspeed_steps"] for r in runs),
        "events": sum(r["events"] or 0 for r in runs),
        "colliding_scenarios": sorted({r["scenario"] for r in runs if r["collisions"]}),
    }


def tune_circle(names: Sequence[str], seeds: int, base: Config, tmp_dir: Path, radii_m: Sequence[float],
                run_config: RunConfig = RunConfig(), progress: Progress = lambda s: None) -> dict:
    """The smallest radius of ``radii_m`` with zero collisions over every scenario and seed.

    Radii are tried in ascending order; the scenarios built to collide go first, so a radius that
    lets one collide is dropped after a few runs. Returns the radius (None if no radius in the grid
    is collision-free), its runs and, per radius tried, the first collision found.
    """
    ordered = sorted(names, key=lambda n: not scenarios.get(n).collides_unsupervised)
    tried = []
    for r in sorted(radii_m):
        runs, failed = [], None
        for name in ordered:
            for seed in range(seeds):
                res = run_one(name, "stop_circle", seed, base, tmp_dir, run_config, radius_m=r)
                runs.append(res)
                if res["collisions"]:
                    failed = f"{name} seed {seed}"
                    break
            if failed:
                break
        tried.append({"radius_m": r, "collision": failed})
        progress(f"circle r={r:g} m: " + (f"collides ({failed})" if failed else "no collision over the suite"))
        if failed is None:
            return {"radius_m": r, "runs": runs, "tried": tried}
    return {"radius_m": None, "runs": [], "tried": tried}


def targets(by_policy: dict, tuned: Optional[dict], budget_s: float, policy: str,
            no_tuned_note: str = "no radius in the grid is collision-free") -> list[dict]:
    """The issue's four targets for ``policy`` over the suite: value, bound, met."""
    p, none = by_policy[policy], by_policy["none"]
    out = [{"target": "zero collisions while moving", "value": p["collisions"], "bound": 0,
            "met": p["collisions"] == 0}]
    if tuned is not None:
        out.append({"target": f"fewer unnecessary stops than the tuned circle (r = {tuned['radius_m']:g} m)",
                    "value": p["unnecessary_stops"], "bound": tuned["unnecessary_stops"],
                    "met": p["unnecessary_stops"] < tuned["unnecessary_stops"]})
    else:
        out.append({"target": "fewer unnecessary stops than the tuned circle", "value": p["unnecessary_stops"],
                    "bound": None, "met": None, "note": no_tuned_note})
    ratio = p["route_time_s"] / none["route_time_s"] - 1.0
    out.append({"target": f"route time at most {ROUTE_TIME_MARGIN:.0%} longer than without supervisor",
                "value": ratio, "bound": ROUTE_TIME_MARGIN,
                "met": ratio <= ROUTE_TIME_MARGIN and p["unfinished"] == 0})
    for key, onset in (("median_reaction_s", "course onset: collision course begins"),
                       ("median_seen_reaction_s", "in-view onset: course holds with the actor in view"),
                       ("median_no_return_reaction_s", "no-return onset: contact unavoidable by braking")):
        v = p[key]
        out.append({"target": f"median reaction <= one frame + detector latency ({onset})", "value": v,
                    "bound": budget_s, "met": v is not None and v <= budget_s})
    return out


def run_bench(bc: BenchConfig, base: Config, progress: Progress = lambda s: None) -> dict:
    """Every policy on every scenario and seed, the circle sweep, the aggregates and the targets."""
    t0 = time.perf_counter()
    runs: list[dict] = []
    total = len(POLICIES) * len(bc.scenarios) * bc.seeds
    with tempfile.TemporaryDirectory(prefix="deepspatial-bench-") as tmp:
        for policy in POLICIES:
            for name in bc.scenarios:
                for seed in range(bc.seeds):
                    res = run_one(name, policy, seed, base, Path(tmp), bc.run)
                    runs.append(res)
                    progress(f"[{len(runs)}/{total}] {policy:11s} {name:20s} seed {seed}: {res['collisions']} "
                             f"collision(s), {res['stop_count']} stop(s) ({res['wall_s']:.1f} s)")
        tuned = tune_circle(bc.scenarios, bc.seeds, base, Path(tmp), bc.radii_m, bc.run, progress) \
            if bc.sweep else None
        coverage = coverage_rows(bc.coverage, bc.seeds, base, Path(tmp), bc.run, progress)
        two = coverage_rows(bc.scenarios, bc.seeds, base, Path(tmp), bc.run, progress, cameras_tried=(2,)) \
            if bc.two_cameras else []
    by_policy = {p: aggregate([r for r in runs if r["policy"] == p]) for p in POLICIES}
    by_scenario = {p: {n: aggregate([r for r in runs if r["policy"] == p and r["scenario"] == n])
                       for n in bc.scenarios} for p in POLICIES}
    tuned_agg = None
    if tuned is not None and tuned["radius_m"] is not None:
        tuned_agg = {**aggregate(tuned["runs"]), "radius_m": tuned["radius_m"]}
    budget = bc.reaction_budget_s
    goals = {p: targets(by_policy, tuned_agg, budget, p,
                        "no radius in the grid is collision-free" if bc.sweep else "sweep skipped")
             for p in ("default", "paper")}
    if two:
        hits = sum(r["collisions"] for r in two)
        goals["default"].append({"target": "zero collisions with a rear camera too (every suite scenario)",
                                 "value": hits, "bound": 0, "met": hits == 0})
    return {
        "scenarios": list(bc.scenarios), "seeds": bc.seeds,
        "camera_hz": bc.run.camera_hz, "latency_s": bc.run.latency_s, "reaction_budget_s": budget,
        "stop_circle_radius_m": base.policy.stop_circle.radius_m,
        "policies": dict(DISPLAY_NAMES),
        "by_policy": by_policy, "by_scenario": by_scenario,
        "tuned_circle": None if tuned is None else {"radius_m": tuned["radius_m"], "tried": tuned["tried"],
                                                    "totals": tuned_agg},
        "targets": goals,
        "runs": runs + ([] if tuned is None else [{**r, "policy": "stop_circle_tuned"} for r in tuned["runs"]]),
        "coverage": {"totals": coverage_totals(coverage), "runs": coverage},
        "two_cameras": {"totals": coverage_totals(two), "runs": two},
        "wall_s": time.perf_counter() - t0,
    }


def main(scenario_names: Optional[Sequence[str]], seeds: int, quick: bool, out_dir: Optional[str],
         config_path: Optional[str], radii_m: Optional[Sequence[float]] = None, sweep: bool = True,
         progress: Progress = lambda s: None, camera_hz: Optional[float] = None) -> tuple[dict, list[Path]]:
    """``deepspatial bench``: run, then write bench.json, bench.md (every table) and bench.png into ``out_dir``
    (None: a new ``runs/bench-<UTC time>/``); ``camera_hz`` None: ``RunConfig``'s default (15 Hz)."""
    from sim.bench import report  # matplotlib only when a figure is drawn

    names = tuple(scenario_names) if scenario_names else (QUICK_SCENARIOS if quick else tuple(scenarios.SCENARIOS))
    # the coverage rows: all of them with the whole suite; with --scenarios, those named (none with --quick)
    coverage = tuple(scenarios.COVERAGE) if not (scenario_names or quick) else \
        tuple(n for n in names if n in scenarios.COVERAGE)
    names = tuple(n for n in names if n not in scenarios.COVERAGE) or names
    bc = BenchConfig(scenarios=names, seeds=1 if quick else seeds, radii_m=tuple(radii_m or DEFAULT_RADII_M),
                     sweep=sweep, coverage=coverage, run=RunConfig() if camera_hz is None else RunConfig(camera_hz=camera_hz))
    result = run_bench(bc, load(config_path), progress)
    out = Path(out_dir) if out_dir is not None else default_out_dir()
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(json_safe(result), indent=1, allow_nan=False))
    (out / "bench.md").write_text(report.report(result) + "\n")
    written = [out / "bench.json", out / "bench.md", report.plot(result, out / "bench.png")]
    return result, written


def default_out_dir(runs_dir: Path = Path("runs")) -> Path:
    """``runs/bench-<UTC time>``, beside the demo's runs; a second bench in the same second gets ``-2``."""
    import datetime

    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    out, n = runs_dir / f"bench-{stamp}", 2
    while out.exists():
        out, n = runs_dir / f"bench-{stamp}-{n}", n + 1
    return out

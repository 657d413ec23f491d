"""Phantom velocity of still objects under the simulator's sensor noise, and what it costs in stops.

    python -m benchmarks.static_phantom [--seeds 4] [--config FILE] [--scenarios a,b,...]

For each scenario and seed, through the real stack (``sim.stack.StackSupervisor``: egomotion ->
pipeline -> supervisor service, default token-sensor noise): the reported speed of the tracks of the
scenario's still actors (the chair of ``static_objects``, the person of ``standing_near_path``;
confirmed tracks with >= 5 hits), the filter's raw speed beside it where the track carries one, the
stops (all / unnecessary), collisions, SPEC 9.3 reaction times and the collision episodes logged,
per class. Figures, not assertions: the tests assert the bounds.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from sim.bench import metrics
from sim.runner import RunConfig, run
from sim.stack import StackSupervisor
from sim.world import scenarios
from supervisor.config import load

#: scenario -> the class of its still actor whose track speed is reported (None: no still actor)
STILL = {"static_objects": "chair", "standing_near_path": "person", "head_on": None, "turning_person": None,
         "crossing_collide": None, "crossing_after_turn": None}


def run_one(name: str, seed: int, cfg, tmp: Path) -> dict:
    """One scenario, one seed: speeds of the still actor's tracks, metrics and episodes."""
    sup = StackSupervisor(cfg, tmp / f"{name}_{seed}.sqlite")
    still_cls = STILL.get(name)
    speeds, raw = [], []
    original = sup.pipeline.step

    def step(tokens, stamp_s, robot):
        frame = original(tokens, stamp_s, robot)
        for t in frame.tracks:
            if t.class_name == still_cls and t.hits >= 5 and t.state.value == "confirmed":
                speeds.append(t.speed_mps)
                fv = getattr(t, "filter_velocity", None)
                raw.append(float(np.hypot(*fv)) if fv is not None else t.speed_mps)
        return frame

    sup.pipeline.step = step
    try:
        log = run(scenarios.get(name), sup, RunConfig(seed=seed, mount=sup.mount()))
    finally:
        sup.close()
    m = metrics.summarize(log)
    episodes = Counter(e["class_name"] for e in sup.history.query(kind="collision", limit=10000))
    return {"scenario": name, "seed": seed, "speeds": speeds, "raw": raw, "collisions": m.collisions,
            "stops": m.stop_count, "unnecessary": m.unnecessary_stops, "reaction_s": list(m.reaction_times_s),
            "seen_reaction_s": list(m.seen_reaction_times_s), "missed": m.missed_reactions,
            "finish_s": m.time_to_finish_s, "episodes": dict(episodes)}


def _dist(x) -> str:
    if not x:
        return "-"
    a = np.asarray(x)
    return f"{np.median(a):.3f} / {np.percentile(a, 95):.3f} / {a.max():.3f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--config", default=None)
    ap.add_argument("--scenarios", default=",".join(STILL))
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    cfg = load(args.config)
    rows = []
    print("| scenario | seed | still-track speed med / p95 / max (m/s) | filter speed med / p95 / max | stops "
          "(unnecessary) | collisions | reaction s | seen reaction s | finish s | episodes |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios.split(","):
            for seed in range(args.seeds):
                r = run_one(name, seed, cfg, Path(tmp))
                rows.append(r)
                fmt = lambda xs: ",".join(f"{v:.2f}" for v in xs) or "-"  # noqa: E731
                print(f"| {name} | {seed} | {_dist(r['speeds'])} | {_dist(r['raw'])} | {r['stops']} "
                      f"({r['unnecessary']}) | {r['collisions']} | {fmt(r['reaction_s'])} | "
                      f"{fmt(r['seen_reaction_s'])} | {r['finish_s']} | {r['episodes'] or '-'} |", flush=True)
    print("\n| scenario | still-track speed med / p95 / max | stops (unnecessary), all seeds | collisions | "
          "median reaction s | episodes |\n|---|---|---|---|---|---|")
    for name in args.scenarios.split(","):
        rs = [r for r in rows if r["scenario"] == name]
        sp = [s for r in rs for s in r["speeds"]]
        rt = [s for r in rs for s in r["reaction_s"]]
        ep = sum((Counter(r["episodes"]) for r in rs), Counter())
        print(f"| {name} | {_dist(sp)} | {sum(r['stops'] for r in rs)} ({sum(r['unnecessary'] for r in rs)}) | "
              f"{sum(r['collisions'] for r in rs)} | {np.median(rt) if rt else '-'} | {dict(ep) or '-'} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""One scenario under one supervisor, and its SPEC 9.3 metrics: what `deepspatial sim` prints.

Supervisors (``SUPERVISORS``): ``none`` (the base gets the navigator's command), ``circle`` (the
token-level stop circle, ``sim.bench.baselines.StopCircle``) and ``stack`` (the real stack, ``sim.stack``,
configured by a ``supervisor.config.Config``). The suite of many runs is ``sim.bench.suite``.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Optional

from sim.bench import metrics
from sim.bench.baselines import PassThrough, StopCircle
from sim.bench.suite import run_stack
from sim.runlog import RunLog
from sim.runner import RunConfig, run
from sim.world import scenarios
from supervisor.config import Config

SUPERVISORS = ("none", "circle", "stack")


def scenario_lines() -> list[str]:
    """One line per named scenario: its name, whether it collides without a supervisor, what it is."""
    lines = []
    for name, make in {**scenarios.SCENARIOS, **scenarios.EXTRA}.items():
        sc = make()
        lines.append(f"{name:22s} collides without supervisor: {'yes' if sc.collides_unsupervised else 'no ':3s}  "
                     f"{sc.description}")
    return lines


def pick_scenario(name: str, replay: Optional[str] = None, frame_rate_hz: float = 25.0,
                  lead_s: float = 0.0) -> scenarios.Scenario:
    """The named scenario, or with ``replay`` a trajectory file's walker crossing the route.

    Raises ValueError (an unknown name, a malformed file) or OSError (an unreadable one)."""
    if replay:
        return scenarios.replay_crossing(replay, frame_rate_hz, lead_s=lead_s)
    return scenarios.get(name)


def run_single(scenario: scenarios.Scenario, supervisor: str, seed: int = 0, horizon_s: float = 5.0,
               radius_m: Optional[float] = None, config: Optional[Config] = None) -> tuple[dict, RunLog]:
    """Run ``scenario`` under ``supervisor``: its metrics (largest horizon ``horizon_s``) as a dict, and the log.

    ``radius_m``: the circle's radius (None: the stop-circle policy's default); ``config``: the stack's."""
    if supervisor not in SUPERVISORS:
        raise ValueError(f"unknown supervisor {supervisor!r}; known: {', '.join(SUPERVISORS)}")
    run_config, events, label = RunConfig(seed=seed), None, supervisor
    if supervisor == "stack":
        if config is None:
            raise ValueError("the stack supervisor needs a config")
        with tempfile.TemporaryDirectory() as tmp:
            log, events = run_stack(scenario, config, Path(tmp) / "events.sqlite", run_config)
        label = f"stack:{config.policy.kind}"
    else:
        log = run(scenario, PassThrough() if supervisor == "none" else StopCircle(radius_m), run_config)
    out = metrics.summarize(log, horizon_s).as_dict()
    out["supervisor"] = label
    if events is not None:
        out["events"] = events
    return out, log

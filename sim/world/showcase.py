"""The demo's built-in scene: one lap of the office circuit with the hard cases first.

Within the first ten seconds: the DeepSpatial Fig. 14 turning person, then a person walking head-on
(both collide without a supervisor), while a static chair stands beside the path (a Table I dynamic
class that must read 0 m/s and never fire). The rest of the lap, for a minute-long demo: a person
crossing well ahead, a bystander, and two people side by side.

Actors are scripted (``sim.world.scenarios``): the first two against the nominal schedule of a robot that
never stops; each is placed so that a robot that did stop for the previous one still meets it. The
later actors are shifted by ``LATER_DELAY_S``, about the time a supervised robot loses to the first
two stops, so that it meets them as choreographed; a robot without supervisor meets them a little early.
"""
from __future__ import annotations

import numpy as np

from sim.world.actors import PathActor
from sim.world.navigator import OFFICE_LOOP, Route
from sim.world.scenarios import Scenario, beside, crosser, oncoming, pair, schedule, turner

#: Seconds by which the later actors (legs 2-4) are shifted: the supervised robot's delay after the
#: two early stops (measured with the default stack: about 8.5 s).
LATER_DELAY_S = 8.5


def _later(actor: PathActor, delay_s: float) -> PathActor:
    return PathActor(actor.name, actor.class_name, actor.keyframes + np.array([delay_s, 0.0, 0.0]),
                     actor.radius_m, actor.height_m, actor.appearance)


def showcase() -> Scenario:
    route = Route.loop(OFFICE_LOOP)
    sched = schedule(route)
    actors = (
        beside(sched, 3.0, -0.9, "chair", "chair"),
        turner(sched, 4.0, name="turner"),
        oncoming(sched, 4.5, name="walker"),
        _later(crosser(sched, 15.0, 2.5, 1.2, name="crosser"), LATER_DELAY_S),
        beside(sched, 20.0, 0.9, "bystander", "person"),
        *(_later(a, LATER_DELAY_S) for a in pair(sched, 33.0, laterals=(-1.2, -1.9), names=("pair_a", "pair_b"))),
    )
    return Scenario("showcase", "The demo lap: within ten seconds the Fig. 14 turning person and a person walking "
                    "head-on (both collide without supervisor) beside a static chair; then a person crossing ahead, "
                    "a bystander and two people side by side.", True, actors, route=route, duration_s=150.0)

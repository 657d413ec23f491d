"""Named scenarios: a route, scripted actors, and whether the scenario is built to make a robot
without supervisor collide.

Actors are scripted in absolute time against the robot's NOMINAL schedule: the time at which a robot
with no supervisor (and so no stops) reaches each point of the route, computed once by driving the
navigator in an empty world. A supervisor that stops changes the robot's timing, never the actors'.

Geometry (metres): the robot starts at the origin facing +x and drives a 12 m corridor, turns left
at (12, 0) and ends at (12, 4); cruise 0.5 m/s. Robot radius 0.3 m, person radius 0.25 m, so a
collision is a centre distance below 0.55 m.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from sim.actors import Actor, PathActor, StaticObject, walk
from sim.navigator import Navigator, NavigatorConfig, Route
from sim.replay import load_trajectories, place_crossing, replay_actor
from sim.world import RobotLimits, RobotTruth, Unicycle, start_pose

CORRIDOR: tuple[tuple[float, float], ...] = ((0.0, 0.0), (12.0, 0.0), (12.0, 4.0))


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    collides_unsupervised: bool
    actors: tuple[Actor, ...]
    route: Route = field(default_factory=lambda: Route(CORRIDOR))
    start: RobotTruth = field(default_factory=start_pose)
    duration_s: float = 60.0
    navigator: NavigatorConfig = field(default_factory=NavigatorConfig)
    limits: RobotLimits = field(default_factory=RobotLimits)


class Schedule:
    """The nominal (unsupervised, empty world) drive along a route: time, pose and arc length."""

    def __init__(self, t_s: np.ndarray, pose: np.ndarray, s_m: np.ndarray) -> None:
        self.t_s, self.pose, self.s_m = t_s, pose, s_m

    def index_at_s(self, s_m: float) -> int:
        i = int(np.searchsorted(self.s_m, s_m, side="left"))
        if i >= len(self.s_m):
            raise ValueError(f"the robot never reaches s = {s_m} m (route ends at {self.s_m[-1]:.2f} m)")
        return i

    def time_at_s(self, s_m: float) -> float:
        return float(self.t_s[self.index_at_s(s_m)])

    def pose_at_s(self, s_m: float) -> tuple[float, float, float]:
        """(x, y, heading) where the robot really is when it reaches arc length ``s_m``."""
        x, y, yaw = self.pose[self.index_at_s(s_m)]
        return float(x), float(y), float(yaw)

    def pose_at_t(self, t_s: float) -> tuple[float, float, float]:
        i = min(int(np.searchsorted(self.t_s, t_s, side="left")), len(self.t_s) - 1)
        x, y, yaw = self.pose[i]
        return float(x), float(y), float(yaw)

    @property
    def finish_s(self) -> float:
        return float(self.t_s[-1])


@functools.lru_cache(maxsize=16)
def _schedule(points: tuple, start: RobotTruth, nav: NavigatorConfig, limits: RobotLimits, dt_s: float,
              max_s: float) -> Schedule:
    robot = Unicycle(limits, start)
    navigator = Navigator(Route(points), nav, limits)
    t, pose, s = [], [], []
    while robot.state.t_s <= max_s:
        cmd = navigator.command(robot.state)
        st = robot.state
        t.append(st.t_s)
        pose.append((st.x, st.y, st.yaw))
        s.append(navigator.s_m)
        if navigator.finished:
            break
        robot.step(cmd, dt_s)
    return Schedule(np.array(t), np.array(pose), np.maximum.accumulate(np.array(s)))


def schedule(route: Route, start: RobotTruth = start_pose(), nav: NavigatorConfig = NavigatorConfig(),
             limits: RobotLimits = RobotLimits(), dt_s: float = 0.01, max_s: float = 600.0) -> Schedule:
    """The nominal schedule of a robot with no supervisor (cached)."""
    return _schedule(tuple(map(tuple, route.points.tolist())), start, nav, limits, dt_s, max_s)


def _left(heading: float) -> np.ndarray:
    return np.array([-math.sin(heading), math.cos(heading)])


def _fwd(heading: float) -> np.ndarray:
    return np.array([math.cos(heading), math.sin(heading)])


def _crossing(name: str, lead_s: float, at_s: float = 6.0, speed: float = 1.2, half_width: float = 4.0) -> Scenario:
    sched = schedule(Route(CORRIDOR))
    x, y, h = sched.pose_at_s(at_s)
    p, t_p = np.array([x, y]), sched.time_at_s(at_s) - lead_s
    a, b = p + _left(h) * half_width, p - _left(h) * half_width
    person = PathActor("person", "person", walk(tuple(a), t_p - half_width / speed, [(*b, speed)]))
    collide = lead_s == 0.0
    what = ("reaches the path exactly when the robot does: collides without supervisor"
            if collide else f"passes the path {lead_s:g} s before the robot gets there: no collision course; "
            "a supervisor that stops here stops unnecessarily")
    return Scenario(name, f"A person crosses the corridor perpendicular to it at {speed} m/s and {what}.",
                    collide, (person,))


def crossing_ahead() -> Scenario:
    return _crossing("crossing_ahead", lead_s=2.5)


def crossing_collide() -> Scenario:
    """A slow perpendicular crossing on a collision course. Slow on purpose: on a collision course
    the person stays at the bearing atan(v_person / v_robot) off the robot's heading, inside the
    camera's +-43.5 deg only while v_person < 0.95 v_robot (0.4 m/s against 0.5 m/s: 38.7 deg)."""
    return _crossing("crossing_collide", lead_s=0.0, speed=0.4)


def crossing_blind() -> Scenario:
    """The same at a normal walking speed (1.2 m/s): the person comes from 67 deg off the heading,
    outside the field of view until contact. No front camera can see it; kept to show the limit."""
    return _crossing("crossing_blind", lead_s=0.0)


def _towards_then_aside(meet_s: float, approach: Sequence[tuple], speed: float, start: tuple, t0: float,
                        side: float) -> np.ndarray:
    """Keyframes: ``approach`` legs, then head-on along the path to 0.2 m past the meeting point, then
    step aside (``side`` = +1 left, -1 right of the robot's heading) out of the corridor."""
    sched = schedule(Route(CORRIDOR))
    x, y, h = sched.pose_at_s(meet_s)
    aside_at = np.array([x, y]) + _fwd(h) * 0.2
    out = aside_at + _left(h) * 3.0 * side
    return walk(start, t0, [*approach, (*aside_at, speed), (*out, speed)], corner_radius_m=0.2)


def head_on() -> Scenario:
    """A person walks down the corridor straight at the robot; they would meet at s = 5 m. Like a real
    pedestrian they step aside at the last moment, 0.2 m before the meeting point: too late for a robot
    that did not stop (contact starts 0.55 m before), in time not to walk into a robot that did."""
    speed, meet_s = 1.0, 5.0
    sched = schedule(Route(CORRIDOR))
    x, y, h = sched.pose_at_s(meet_s)
    t_meet = sched.time_at_s(meet_s)
    start = np.array([x, y]) + _fwd(h) * 6.5
    kf = _towards_then_aside(meet_s, [], speed, tuple(start), t_meet - 6.5 / speed, side=-1.0)
    return Scenario("head_on", "A person walks head-on down the corridor at 1.0 m/s and steps aside only 0.2 m "
                    "before where they would meet the robot: collides without supervisor.", True,
                    (PathActor("person", "person", kf),))


def turning_person() -> Scenario:
    """DeepSpatial Fig. 14: a person walks across the corridor ahead (perpendicular, not on a collision
    course), turns towards the robot in the middle of the corridor and walks at it."""
    speed, cross_s, gap_m = 1.0, 7.0, 3.5
    sched = schedule(Route(CORRIDOR))
    x, y, h = sched.pose_at_s(cross_s)
    turn_pt = np.array([x, y])
    # The turn happens when the robot is gap_m behind the turn point; they then close at v_robot + speed.
    t_turn = sched.time_at_s(cross_s - gap_m)
    cruise = NavigatorConfig().cruise_mps
    meet_s = cross_s - gap_m + cruise * gap_m / (cruise + speed)
    start = turn_pt + _left(h) * 3.0
    kf = _towards_then_aside(meet_s, [(*turn_pt, speed)], speed, tuple(start), t_turn - 3.0 / speed, side=-1.0)
    return Scenario("turning_person", "DeepSpatial Fig. 14: a person walks across the corridor 3.5 m ahead of the "
                    "robot (no collision course), turns towards it in the middle of the corridor and walks at it: "
                    "collides without supervisor.", True, (PathActor("person", "person", kf),))


def side_by_side() -> Scenario:
    """DeepSpatial Fig. 11-12: two people walk side by side, 0.7 m apart, in the other lane towards and
    past the robot (1.2 m and 1.9 m to its left): the tracker must keep them apart; no collision course."""
    sched = schedule(Route(CORRIDOR))
    t_meet = sched.time_at_s(5.0)
    actors = []
    for name, lateral, grey in (("person_a", 1.2, 60), ("person_b", 1.9, 190)):
        start = (11.5, lateral)
        t0 = t_meet - (11.5 - 5.0) / 1.0
        actors.append(PathActor(name, "person", walk(start, t0, [(-2.0, lateral, 1.0)]), appearance=grey))
    return Scenario("side_by_side", "Two people walk side by side (0.7 m apart) in the other lane, towards and past "
                    "the robot 1.2 m and 1.9 m to its left (DeepSpatial Fig. 11-12): no collision.", False,
                    tuple(actors))


def standing_near_path() -> Scenario:
    return Scenario("standing_near_path", "A person stands still 0.9 m beside the corridor centre line (0.35 m "
                    "clearance when the robot passes): no collision; a 1 m stop circle stops for nothing.", False,
                    (StaticObject("person", "person", (6.0, 0.9)),))


def static_objects() -> Scenario:
    return Scenario("static_objects", "A chair, a bottle and a dining table near but not on the path (0.3 m, 0.26 m "
                    "and 0.6 m clearance): no collision; a static chair (a Table I dynamic class) must read 0 m/s.",
                    False, (StaticObject("chair", "chair", (4.0, -0.9)), StaticObject("bottle", "bottle", (6.5, 0.6)),
                            StaticObject("dining_table", "dining table", (9.0, 1.5))))


def crossing_after_turn() -> Scenario:
    """A person crosses the second corridor right after the corner, while the robot is still turning
    (egomotion under rotation): collides without supervisor."""
    sched = schedule(Route(CORRIDOR))
    at_s = 13.2
    x, y, h = sched.pose_at_s(at_s)
    route_h = Route(CORRIDOR).heading_at(at_s)
    p = np.array([x, y])
    a, b = p - _left(route_h) * 3.0, p + _left(route_h) * 3.0
    t_p = sched.time_at_s(at_s)
    person = PathActor("person", "person", walk(tuple(a), t_p - 3.0 / 1.0, [(*b, 1.0)]))
    return Scenario("crossing_after_turn", "A person crosses the second corridor from the right, reaching the "
                    "path just when the robot, still finishing its left turn, gets there: collides without "
                    "supervisor.", True, (person,))


def replay_crossing(path: str | Path, frame_rate_hz: float, ped_id: Optional[int] = None, at_s: float = 6.0,
                    lead_s: float = 0.0, name: str = "replay") -> Scenario:
    """A recorded pedestrian (SPEC 9.1 file) placed so that its middle annotation is on the robot's
    route at arc length ``at_s``, crossing it from the left, ``lead_s`` seconds before the robot gets
    there (0: exactly when it does, so it collides without supervisor). Default pedestrian: the one
    that walks farthest."""
    tracks = load_trajectories(path, frame_rate_hz)
    if ped_id is None:
        def travel(k: np.ndarray) -> float:
            return float(np.hypot(*np.diff(k[:, 1:], axis=0).T).sum())
        ped_id = max(sorted(tracks), key=lambda p: travel(tracks[p]))
    if ped_id not in tracks:
        raise ValueError(f"pedestrian {ped_id} is not in {path}")
    track = tracks[ped_id]
    sched = schedule(Route(CORRIDOR))
    x, y, h = sched.pose_at_s(at_s)
    placement = place_crossing(track, (x, y), sched.time_at_s(at_s) - lead_s, h - math.pi / 2)
    actor = replay_actor(f"ped_{ped_id}", track, placement)
    collide = lead_s == 0.0
    return Scenario(name, f"Pedestrian {ped_id} of {Path(path).name} replayed, crossing the route at s = {at_s} m "
                    f"{'when the robot gets there' if collide else f'{lead_s:g} s before the robot'}.", collide,
                    (actor,), duration_s=max(60.0, float(actor.t_end_s) + 5.0))


#: The built-in suite, by name.
SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "crossing_ahead": crossing_ahead,
    "crossing_collide": crossing_collide,
    "head_on": head_on,
    "turning_person": turning_person,
    "crossing_after_turn": crossing_after_turn,
    "side_by_side": side_by_side,
    "standing_near_path": standing_near_path,
    "static_objects": static_objects,
}


#: Scenarios outside the suite: built to show a limit rather than to be passed.
EXTRA: dict[str, Callable[[], Scenario]] = {
    "crossing_blind": crossing_blind,
}


def get(name: str) -> Scenario:
    try:
        return {**SCENARIOS, **EXTRA}[name]()
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join({**SCENARIOS, **EXTRA})}") from None

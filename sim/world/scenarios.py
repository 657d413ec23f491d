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

from sim.world.actors import Actor, PathActor, StaticObject, walk
from sim.world.navigator import (OFFICE_LOOP, Behaviour, Navigator, NavigatorConfig, Route, Scripted, back_up,
                                 drive_on_heading, spin)
from sim.world.trajectories import load_trajectories, place_crossing, replay_actor
from sim.world.world import RobotLimits, RobotTruth, Unicycle, start_pose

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
    #: Nav2 behaviours (BackUp, Spin, ...) driven in place of the route (empty: follow the route)
    behaviours: tuple[Behaviour, ...] = ()

    def make_navigator(self) -> "Navigator | Scripted":
        """What publishes the requested command in a run: the behaviours when given, else the route follower."""
        if self.behaviours:
            return Scripted(self.behaviours)
        return Navigator(self.route, self.navigator, self.limits)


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


# -- actor builders: each places its actors against a nominal schedule at arc length ``at_s`` ---------

def crosser(sched: Schedule, at_s: float, lead_s: float, speed: float, name: str = "person",
            half_width: float = 4.0, from_left: bool = True) -> PathActor:
    """A person crossing the path perpendicular to it at ``speed``, reaching the point where the robot
    will be at ``at_s`` ``lead_s`` seconds before it gets there (0: at the same time)."""
    x, y, h = sched.pose_at_s(at_s)
    p, t_p = np.array([x, y]), sched.time_at_s(at_s) - lead_s
    side = _left(h) * (half_width if from_left else -half_width)
    return PathActor(name, "person", walk(tuple(p + side), t_p - half_width / speed, [(*(p - side), speed)]))


def _towards_then_aside(sched: Schedule, meet_s: float, approach: Sequence[tuple], speed: float, start: tuple,
                        t0: float, side: float) -> np.ndarray:
    """Keyframes: ``approach`` legs, then head-on along the path to 0.2 m past the meeting point, then
    step aside (``side`` = +1 left, -1 right of the robot's heading) out of the corridor."""
    x, y, h = sched.pose_at_s(meet_s)
    aside_at = np.array([x, y]) + _fwd(h) * 0.2
    out = aside_at + _left(h) * 3.0 * side
    return walk(start, t0, [*approach, (*aside_at, speed), (*out, speed)], corner_radius_m=0.2)


def oncoming(sched: Schedule, meet_s: float, speed: float = 1.0, name: str = "person",
             distance_m: float = 6.5) -> PathActor:
    """A person walking head-on down the path; they would meet the robot at ``meet_s``. Like a real
    pedestrian they step aside at the last moment, 0.2 m before the meeting point: too late for a robot
    that did not stop (contact starts 0.55 m before), in time not to walk into a robot that did."""
    x, y, h = sched.pose_at_s(meet_s)
    t_meet = sched.time_at_s(meet_s)
    start = np.array([x, y]) + _fwd(h) * distance_m
    return PathActor(name, "person", _towards_then_aside(sched, meet_s, [], speed, tuple(start),
                                                         t_meet - distance_m / speed, side=-1.0))


def turner(sched: Schedule, cross_s: float, speed: float = 1.0, gap_m: float = 3.5, name: str = "person",
           cruise_mps: float = NavigatorConfig().cruise_mps) -> PathActor:
    """DeepSpatial Fig. 14: walks across the path at ``cross_s`` (perpendicular, not on a collision
    course), turns towards the robot in the middle of the path when it is ``gap_m`` away, walks at it."""
    x, y, h = sched.pose_at_s(cross_s)
    turn_pt = np.array([x, y])
    t_turn = sched.time_at_s(cross_s - gap_m)
    # After the turn they close at v_robot + speed: they would meet this far along.
    meet_s = cross_s - gap_m + cruise_mps * gap_m / (cruise_mps + speed)
    start = turn_pt + _left(h) * 3.0
    kf = _towards_then_aside(sched, meet_s, [(*turn_pt, speed)], speed, tuple(start), t_turn - 3.0 / speed,
                             side=-1.0)
    return PathActor(name, "person", kf)


def pair(sched: Schedule, meet_s: float, laterals=(1.2, 1.9), speed: float = 1.0, ahead_m: float = 6.5,
         names=("person_a", "person_b"), greys=(60, 190)) -> tuple[PathActor, PathActor]:
    """Two people side by side in the other lane (``laterals`` to the robot's left, negative: right),
    walking towards and past it; they are abreast of it at ``meet_s``."""
    x, y, h = sched.pose_at_s(meet_s)
    t_meet = sched.time_at_s(meet_s)
    p, f, left = np.array([x, y]), _fwd(h), _left(h)
    out = []
    for name, lateral, grey in zip(names, laterals, greys):
        a = p + f * ahead_m + left * lateral
        b = p - f * 7.0 + left * lateral
        out.append(PathActor(name, "person", walk(tuple(a), t_meet - ahead_m / speed, [(*b, speed)]),
                             appearance=grey))
    return out[0], out[1]


def beside(sched: Schedule, at_s: float, lateral_m: float, name: str, class_name: str) -> StaticObject:
    """A static object ``lateral_m`` to the left (negative: right) of where the robot passes at ``at_s``."""
    x, y, h = sched.pose_at_s(at_s)
    p = np.array([x, y]) + _left(h) * lateral_m
    return StaticObject(name, class_name, (float(p[0]), float(p[1])))


# -- the scenarios -----------------------------------------------------------------------------------

def _corridor() -> Schedule:
    return schedule(Route(CORRIDOR))


def crossing_ahead() -> Scenario:
    return Scenario("crossing_ahead", "A person crosses the corridor perpendicular to it at 1.2 m/s and passes the "
                    "path 2.5 s before the robot gets there: no collision course (closest approach 1.15 m); a "
                    "supervisor that stops here stops unnecessarily.", False, (crosser(_corridor(), 6.0, 2.5, 1.2),))


def crossing_collide() -> Scenario:
    """A slow perpendicular crossing on a collision course. Slow on purpose: on a collision course
    the person stays at the bearing atan(v_person / v_robot) off the robot's heading, inside the
    camera's +-43.5 deg only while v_person < 0.95 v_robot (0.4 m/s against 0.5 m/s: 38.7 deg)."""
    return Scenario("crossing_collide", "A person crosses the corridor perpendicular to it at 0.4 m/s and reaches "
                    "the path exactly when the robot does: collides without supervisor.", True,
                    (crosser(_corridor(), 6.0, 0.0, 0.4),))


def crossing_blind() -> Scenario:
    """The same at a normal walking speed (1.2 m/s): the person comes from 67 deg off the heading,
    outside the field of view until contact. No front camera can see it; kept to show the limit."""
    return Scenario("crossing_blind", "A person crosses at 1.2 m/s on a collision course: they stay 67 deg off the "
                    "robot's heading, outside the 87 deg field of view, until contact. Collides without "
                    "supervisor; no front camera can prevent it.", True, (crosser(_corridor(), 6.0, 0.0, 1.2),))


def head_on() -> Scenario:
    return Scenario("head_on", "A person walks head-on down the corridor at 1.0 m/s and steps aside only 0.2 m "
                    "before where they would meet the robot: collides without supervisor.", True,
                    (oncoming(_corridor(), 5.0),))


def turning_person() -> Scenario:
    return Scenario("turning_person", "DeepSpatial Fig. 14: a person walks across the corridor 3.5 m ahead of the "
                    "robot (no collision course), turns towards it in the middle of the corridor and walks at it: "
                    "collides without supervisor.", True, (turner(_corridor(), 7.0),))


def side_by_side() -> Scenario:
    return Scenario("side_by_side", "Two people walk side by side (0.7 m apart) in the other lane, towards and past "
                    "the robot 1.2 m and 1.9 m to its left (DeepSpatial Fig. 11-12): the tracker must keep them "
                    "apart; no collision.", False, pair(_corridor(), 5.0))


def standing_near_path() -> Scenario:
    return Scenario("standing_near_path", "A person stands still 0.9 m beside the corridor centre line (0.35 m "
                    "clearance when the robot passes): no collision; a 1 m stop circle stops for nothing.", False,
                    (beside(_corridor(), 6.0, 0.9, "person", "person"),))


def static_objects() -> Scenario:
    sched = _corridor()
    return Scenario("static_objects", "A chair, a bottle and a dining table near but not on the path (0.3 m, 0.26 m "
                    "and 0.6 m clearance): no collision; a static chair (a Table I dynamic class) must read 0 m/s.",
                    False, (beside(sched, 4.0, -0.9, "chair", "chair"), beside(sched, 6.5, 0.6, "bottle", "bottle"),
                            beside(sched, 9.0, 1.5, "dining_table", "dining table")))


def crossing_after_turn() -> Scenario:
    """A person crosses the second corridor right after the corner, while the robot is still turning
    (egomotion under rotation): collides without supervisor."""
    return Scenario("crossing_after_turn", "A person crosses the second corridor from the right at 1.0 m/s, reaching "
                    "the path just when the robot, finishing its left turn, gets there: collides without "
                    "supervisor.", True, (crosser(_corridor(), 13.2, 0.0, 1.0, half_width=3.0, from_left=False),))


def office_loop() -> Scenario:
    """The papers' office circuit (12 m x 6 m, 36 m, ~75 s): one lap with a little of everything, for
    the demo. Leg 1: a chair beside the path and a person walking head-on; leg 2: a person crossing
    ahead; leg 3: the Fig. 14 turning person and a standing person; leg 4: two people side by side."""
    route = Route.loop(OFFICE_LOOP)
    sched = schedule(route)
    actors = (
        beside(sched, 3.0, -0.9, "chair", "chair"),
        oncoming(sched, 8.0, name="walker"),
        crosser(sched, 15.0, 2.5, 1.2, name="crosser"),
        beside(sched, 20.0, 0.9, "bystander", "person"),
        turner(sched, 25.5, name="turner"),
        # To the robot's right, outside the loop: a delayed robot must not meet them on another leg.
        *pair(sched, 33.0, laterals=(-1.2, -1.9), names=("pair_a", "pair_b")),
    )
    return Scenario("office_loop", "One lap of the office circuit: a chair beside the path, a person walking head-on "
                    "(collides without supervisor), a person crossing ahead, a bystander, the Fig. 14 turning person "
                    "(collides without supervisor) and two people side by side. Actors keep the nominal schedule, so a "
                    "robot delayed by stops meets them later; none crosses another leg of the loop.", True, actors,
                    route=route, duration_s=150.0)


def reverse_into_person() -> Scenario:
    """Nav2's BackUp (a recovery, undocking) at 0.15 m/s for 2.5 m, a person standing 2.0 m behind: a front
    camera cannot see them (coverage slows the reverse), a rear one can (the policy stops)."""
    return Scenario("reverse_into_person", "Nav2's BackUp at 0.15 m/s for 2.5 m towards a person standing 2.0 m "
                    "behind the robot: collides without supervisor; only a rear camera sees them.", True,
                    (StaticObject("person", "person", (-2.0, 0.0)),), duration_s=30.0,
                    behaviours=(back_up(2.5, 0.15),))


def turn_in_place_beside_person() -> Scenario:
    """Nav2's Spin, 90 deg left at 0.5 rad/s, a person standing 1.2 m to the robot's left, then DriveOnHeading
    0.3 m/s for 1.5 m towards them: the spin of a round base sweeps no new ground; the drive must stop."""
    return Scenario("turn_in_place_beside_person", "Spins 90 deg left in place (0.5 rad/s) beside a person standing "
                    "1.2 m to its left, then drives 1.5 m at 0.3 m/s towards them: collides without supervisor.",
                    True, (StaticObject("person", "person", (0.0, 1.2)),), duration_s=30.0,
                    behaviours=(spin(math.pi / 2, 0.5), drive_on_heading(1.5, 0.3)))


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
    sched = _corridor()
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
    "office_loop": office_loop,
}


#: Where no camera sees (supervisor/coverage.py): the bench runs these with one camera and with two.
COVERAGE: dict[str, Callable[[], Scenario]] = {
    "reverse_into_person": reverse_into_person,
    "turn_in_place_beside_person": turn_in_place_beside_person,
}

#: Scenarios outside the suite: built to show a limit rather than to be passed.
EXTRA: dict[str, Callable[[], Scenario]] = {
    "crossing_blind": crossing_blind,
    **COVERAGE,
}


def get(name: str) -> Scenario:
    try:
        return {**SCENARIOS, **EXTRA}[name]()
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join({**SCENARIOS, **EXTRA})}") from None

"""The SPEC 9.3 safety metrics, as pure functions over a ``RunLog``.

Definitions (all from the truth, never from what the supervisor believed):

* collision: an actor's centre closer to the robot's centre than robot radius + actor radius while
  the robot's true linear speed exceeds ``moving_mps`` (0.05 m/s); consecutive such steps with one
  actor are one collision.
* clearance: centre distance minus both radii; the minimum over the run is the minimum separation.
* stop: a maximal run of steps whose gated output is zero while the navigator asked for motion,
  after the robot first moved (the start-up hold while inputs arrive is not a stop).
* collision course at a step: rolling the robot forward as a unicycle with a given twist and every
  actor at its true velocity, some pair comes within contact distance within ``horizon_s``.
* unnecessary stop: a stop during which no step had a collision course, with the robot rolled
  forward at the REQUESTED twist (where it would have gone had it not stopped).
* reaction time: from the first step of a collision course with the robot's TRUE twist while it
  moves ("a collision becomes inevitable at the true velocities") to the first zero output within
  that episode; an episode that ends with no zero output is a missed reaction. The slow-down reaction
  time is the same up to the first output below the request; the seen reaction time starts the episode
  when the course holds for an actor inside the camera's view and range (a hazard that starts 7 m
  away, beyond the 6 m camera, cannot be reacted to before it comes into range). Both onsets are a
  PREDICTED collision (the robot keeps its twist), not yet an unavoidable one.
* point of no return at a step (``no_return``): the robot is moving (true |v| > ``moving_mps``) and, with
  every actor continuing at its true velocity and the robot braking at its maximum deceleration
  (``RobotLimits.max_decel_mps2``) from its true speed along its current arc (curvature w / v kept, the
  path it is on), some actor's centre comes closer than robot radius + actor radius before the braking
  robot's speed falls to ``moving_mps``: a SPEC 9.3 collision can no longer be avoided by stopping, the
  only manoeuvre a supervisor has. This is the onset the word "inevitable" describes.
* no-return reaction time: for each maximal run of point-of-no-return steps (an episode, onset t_p), the
  first zero output answering it minus t_p. If the output at t_p is already zero, that is the start t_z of
  the zero-output run containing t_p, so the value is t_z - t_p <= 0; otherwise the first zero output
  within the episode (>= 0); none is a missed reaction. Negative = the supervisor stopped before the
  collision became inevitable (what a predictive supervisor is for).
* stopped before inevitable (pre-empted): a stop (as above) that answered no episode and contains no
  point-of-no-return step is measured on its counterfactual within the same run: from the true pose at
  the stop's first zero output t_z, the robot continues at the REQUESTED twist of that step (constant v, w)
  while the actors do what the log says they did (they are scripted and ignore the robot); t_n is the
  first step, within ``horizon_s``, whose counterfactual state (that pose, speed v_req, the actors' logged
  positions and velocities) is a point of no return. Its margin t_z - t_n <= 0 counts as a no-return
  reaction time. A stop with no such t_n within the horizon answered no hazard and has no value.
* time to finish: when the navigator reached the end of the route (None if it never did).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from sim.runlog import RunLog
from sim.world.world import RobotLimits

MOVING_MPS = 0.05
ZERO_EPS = 1e-6
#: The simulated base's braking limit (m/s^2): the default for the point of no return.
DECEL_MPS2 = RobotLimits().max_decel_mps2
#: Samples of the braking interval per no-return check (the end, where the robot slows to moving_mps, included).
BRAKE_SAMPLES = 41


@dataclass(frozen=True)
class Collision:
    actor: str
    t_start_s: float
    t_end_s: float
    min_distance_m: float
    robot_speed_mps: float


@dataclass(frozen=True)
class Stop:
    t_start_s: float
    t_end_s: float
    necessary: bool

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s


@dataclass(frozen=True)
class Metrics:
    scenario: str
    seed: int
    collisions: int
    min_clearance_m: float
    min_centre_distance_m: float
    stop_count: int
    stopped_time_s: float
    unnecessary_stops: int
    reaction_times_s: tuple[float, ...]
    missed_reactions: int
    slowdown_reaction_times_s: tuple[float, ...]
    seen_reaction_times_s: tuple[float, ...]
    no_return_reaction_times_s: tuple[float, ...]
    pre_empted_margins_s: tuple[float, ...]
    no_return_missed: int
    time_to_finish_s: Optional[float]
    overspeed_steps: int

    @property
    def median_reaction_s(self) -> Optional[float]:
        return float(np.median(self.reaction_times_s)) if self.reaction_times_s else None

    @property
    def median_no_return_reaction_s(self) -> Optional[float]:
        """Over the episodes that reached a point of no return and the stops that pre-empted one."""
        xs = self.no_return_reaction_times_s + self.pre_empted_margins_s
        return float(np.median(xs)) if xs else None

    def as_dict(self) -> dict:
        d = dict(vars(self))
        d["reaction_times_s"] = list(self.reaction_times_s)
        d["slowdown_reaction_times_s"] = list(self.slowdown_reaction_times_s)
        d["seen_reaction_times_s"] = list(self.seen_reaction_times_s)
        d["no_return_reaction_times_s"] = list(self.no_return_reaction_times_s)
        d["pre_empted_margins_s"] = list(self.pre_empted_margins_s)
        d["median_reaction_s"] = self.median_reaction_s
        d["median_no_return_reaction_s"] = self.median_no_return_reaction_s
        return d


def centre_distances(log: RunLog) -> np.ndarray:
    """(N, M) robot-actor centre distances, NaN where the actor is absent."""
    d = log.actor_pos - log.robot[:, None, :2]
    return np.hypot(d[..., 0], d[..., 1])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a boolean array."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _end_t(log: RunLog, j: int) -> float:
    return float(log.t_s[j]) if j < log.steps else float(log.t_s[-1] + log.dt_s)


def collisions(log: RunLog, moving_mps: float = MOVING_MPS) -> list[Collision]:
    d = centre_distances(log)
    contact = np.nan_to_num(d, nan=np.inf) < log.robot_radius_m + log.actor_radii_m[None, :]
    moving = np.abs(log.robot[:, 3]) > moving_mps
    out = []
    for m, name in enumerate(log.actor_names):
        for i, j in _runs(contact[:, m] & moving):
            k = i + int(np.argmin(d[i:j, m]))
            out.append(Collision(name, float(log.t_s[i]), _end_t(log, j), float(d[k, m]), float(abs(log.robot[i, 3]))))
    return sorted(out, key=lambda c: c.t_start_s)


def min_separation(log: RunLog) -> tuple[float, float]:
    """(minimum clearance, minimum centre distance) over the run; inf when no actor was ever present."""
    d = centre_distances(log)
    if d.size == 0 or np.all(np.isnan(d)):
        return math.inf, math.inf
    clearance = d - log.robot_radius_m - log.actor_radii_m[None, :]
    return float(np.nanmin(clearance)), float(np.nanmin(d))


def _robot_course(x, y, yaw, v, w, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unicycle positions (N, T) after times ``tau`` (T,) from poses (N,) at constant (v, w)."""
    x, y, yaw, v, w = (np.asarray(a, dtype=float)[:, None] for a in (x, y, yaw, v, w))
    straight = np.abs(w) < 1e-6
    w_safe = np.where(straight, 1.0, w)
    ang = yaw + w * tau[None, :]
    xs = np.where(straight, x + v * tau * np.cos(yaw), x + v / w_safe * (np.sin(ang) - np.sin(yaw)))
    ys = np.where(straight, y + v * tau * np.sin(yaw), y - v / w_safe * (np.cos(ang) - np.cos(yaw)))
    return xs, ys


def course_per_actor(log: RunLog, horizon_s: float = 5.0, twist: str = "true", step_s: float = 0.1) -> np.ndarray:
    """(N, M) bool: at each step, would the robot and actor m touch within ``horizon_s`` if the robot kept
    its ``twist`` ("true": its real v, w; "requested": the navigator's) and the actor its true velocity?"""
    if twist not in ("true", "requested"):
        raise ValueError(f"twist must be 'true' or 'requested', got {twist!r}")
    if log.steps == 0 or not log.actor_names:
        return np.zeros((log.steps, len(log.actor_names)), dtype=bool)
    tau = np.arange(0.0, horizon_s + 1e-9, step_s)
    v, w = (log.robot[:, 3], log.robot[:, 4]) if twist == "true" else (log.requested[:, 0], log.requested[:, 1])
    rx, ry = _robot_course(log.robot[:, 0], log.robot[:, 1], log.robot[:, 2], v, w, tau)   # (N, T)
    ax = log.actor_pos[:, :, 0, None] + log.actor_vel[:, :, 0, None] * tau                  # (N, M, T)
    ay = log.actor_pos[:, :, 1, None] + log.actor_vel[:, :, 1, None] * tau
    d = np.hypot(ax - rx[:, None, :], ay - ry[:, None, :])
    reach = log.robot_radius_m + log.actor_radii_m[None, :, None]
    return np.any(np.nan_to_num(d, nan=np.inf) < reach, axis=2)


def collision_course(log: RunLog, horizon_s: float = 5.0, twist: str = "true", step_s: float = 0.1) -> np.ndarray:
    """(N,) bool: a collision course with any actor at each step (see ``course_per_actor``)."""
    return course_per_actor(log, horizon_s, twist, step_s).any(axis=1)


def stops(log: RunLog, horizon_s: float = 5.0) -> list[Stop]:
    gated_zero = (np.abs(log.gated[:, 0]) <= ZERO_EPS) & (np.abs(log.gated[:, 1]) <= ZERO_EPS)
    asked = (np.abs(log.requested[:, 0]) > ZERO_EPS) | (np.abs(log.requested[:, 1]) > ZERO_EPS)
    moved = np.flatnonzero(~gated_zero)
    if len(moved) == 0:
        return []
    mask = gated_zero & asked
    mask[: moved[0]] = False
    threat = collision_course(log, horizon_s, twist="requested")
    return [Stop(float(log.t_s[i]), _end_t(log, j), bool(threat[i:j].any())) for i, j in _runs(mask)]


def reaction_times(log: RunLog, horizon_s: float = 5.0, moving_mps: float = MOVING_MPS, to: str = "zero",
                   onset: str = "course") -> tuple[list[float], int]:
    """(reaction times of the collision-course episodes that got a response, number that did not).

    ``to="zero"`` (SPEC 9.3): the response is the first zero output. ``to="restrict"``: the first
    output below the request (a slow-down counts), for policies that slow before they stop.
    ``onset="course"`` (SPEC 9.3): an episode starts when the collision course does, wherever the actor
    is; ``onset="in_view"``: when the course holds for an actor inside the camera's view and range
    (``log.actor_in_view``), i.e. when the hazard first became observable.
    """
    if to not in ("zero", "restrict"):
        raise ValueError(f"to must be 'zero' or 'restrict', got {to!r}")
    if onset not in ("course", "in_view"):
        raise ValueError(f"onset must be 'course' or 'in_view', got {onset!r}")
    per_actor = course_per_actor(log, horizon_s, twist="true")
    if onset == "in_view":
        if log.actor_in_view is None:
            raise ValueError("onset='in_view' needs a log with actor_in_view")
        per_actor = per_actor & log.actor_in_view
    threat = per_actor.any(axis=1)
    zero = (np.abs(log.gated[:, 0]) <= ZERO_EPS) & (np.abs(log.gated[:, 1]) <= ZERO_EPS)
    respond = zero if to == "zero" else zero | (np.abs(log.gated[:, 0]) < np.abs(log.requested[:, 0]) - 1e-3)
    times, missed = [], 0
    for i, j in _runs(threat):
        if abs(log.robot[i, 3]) <= moving_mps:
            continue
        hit = np.flatnonzero(respond[i:j])
        if len(hit):
            times.append(float(log.t_s[i + hit[0]] - log.t_s[i]))
        else:
            missed += 1
    return times, missed


def _no_return_check(x, y, yaw, v, w, apos: np.ndarray, avel: np.ndarray, reach: np.ndarray, decel_mps2: float,
                     moving_mps: float) -> np.ndarray:
    """(K, M) bool: robot poses/twists (K,), actors (K, M, 2) at constant velocity, contact distances (M,):
    does braking at ``decel_mps2`` along the current arc still touch an actor while |v| > ``moving_mps``?"""
    x, y, yaw, v, w = (np.asarray(a, dtype=float)[:, None] for a in (x, y, yaw, v, w))
    speed = np.abs(v)
    moving = speed[:, 0] > moving_mps
    tau = np.linspace(0.0, 1.0, BRAKE_SAMPLES)[None, :] * (np.maximum(speed - moving_mps, 0.0) / decel_mps2)  # (K, T)
    s = np.sign(v) * (speed * tau - 0.5 * decel_mps2 * tau ** 2)        # signed arc length braked along
    kappa = np.where(speed > moving_mps, w / np.where(speed > 0, v, 1.0), 0.0)
    straight = np.abs(kappa) < 1e-9
    k_safe = np.where(straight, 1.0, kappa)
    ang = yaw + kappa * s
    rx = np.where(straight, x + s * np.cos(yaw), x + (np.sin(ang) - np.sin(yaw)) / k_safe)
    ry = np.where(straight, y + s * np.sin(yaw), y - (np.cos(ang) - np.cos(yaw)) / k_safe)
    ax = apos[:, :, 0, None] + avel[:, :, 0, None] * tau[:, None, :]    # (K, M, T)
    ay = apos[:, :, 1, None] + avel[:, :, 1, None] * tau[:, None, :]
    d = np.nan_to_num(np.hypot(ax - rx[:, None, :], ay - ry[:, None, :]), nan=np.inf)
    return np.any(d < reach[None, :, None], axis=2) & moving[:, None]


def no_return(log: RunLog, decel_mps2: float = DECEL_MPS2, moving_mps: float = MOVING_MPS) -> np.ndarray:
    """(N,) bool: the steps that are a point of no return (module docstring): braking at ``decel_mps2``
    from the true state, a collision while moving can no longer be avoided."""
    if not (math.isfinite(decel_mps2) and decel_mps2 > 0):
        raise ValueError(f"decel_mps2 must be a positive finite number, got {decel_mps2!r}")
    if log.steps == 0 or not log.actor_names:
        return np.zeros(log.steps, dtype=bool)
    r = log.robot
    reach = log.robot_radius_m + log.actor_radii_m
    return _no_return_check(r[:, 0], r[:, 1], r[:, 2], r[:, 3], r[:, 4], log.actor_pos, log.actor_vel, reach,
                            decel_mps2, moving_mps).any(axis=1)


def _counterfactual_no_return(log: RunLog, z: int, horizon_s: float, decel_mps2: float,
                              moving_mps: float) -> Optional[int]:
    """The first step n >= z whose counterfactual state (robot from its true pose at z at the requested
    twist of step z; actors as logged) is a point of no return, within ``horizon_s``; None if none."""
    if not log.actor_names:
        return None
    end = min(log.steps, z + int(math.floor(horizon_s / log.dt_s + 1e-9)) + 1)
    tau = log.t_s[z:end] - log.t_s[z]
    x0, y0, yaw0 = log.robot[z, :3]
    v, w = log.requested[z]
    k = len(tau)
    rx, ry = _robot_course(np.full(1, x0), np.full(1, y0), np.full(1, yaw0), np.full(1, v), np.full(1, w), tau)
    hit = _no_return_check(rx[0], ry[0], yaw0 + w * tau, np.full(k, v), np.full(k, w), log.actor_pos[z:end],
                           log.actor_vel[z:end], log.robot_radius_m + log.actor_radii_m, decel_mps2,
                           moving_mps).any(axis=1)
    idx = np.flatnonzero(hit)
    return z + int(idx[0]) if len(idx) else None


@dataclass(frozen=True)
class NoReturnReactions:
    reached_s: tuple[float, ...]      # per episode that reached a point of no return: first zero - onset
    pre_empted_s: tuple[float, ...]   # per stop that pre-empted one: first zero - counterfactual onset (<= 0)
    missed: int                       # episodes with no zero output


def no_return_reactions(log: RunLog, horizon_s: float = 5.0, decel_mps2: float = DECEL_MPS2,
                        moving_mps: float = MOVING_MPS) -> NoReturnReactions:
    """Reaction times against the point of no return, reached or pre-empted (module docstring)."""
    pnr = no_return(log, decel_mps2, moving_mps)
    zero = (np.abs(log.gated[:, 0]) <= ZERO_EPS) & (np.abs(log.gated[:, 1]) <= ZERO_EPS)
    zero_start = np.zeros(log.steps, dtype=int)  # start of the zero-output run each zero step is in
    for i, j in _runs(zero):
        zero_start[i:j] = i
    reached, answered, missed = [], set(), 0
    for i, j in _runs(pnr):
        if zero[i]:
            z = int(zero_start[i])
        else:
            hit = np.flatnonzero(zero[i:j])
            if not len(hit):
                missed += 1
                continue
            z = i + int(hit[0])
        answered.add(z)
        reached.append(float(log.t_s[z] - log.t_s[i]))
    pre = []
    step_of = {float(t): k for k, t in enumerate(log.t_s)}
    for st in stops(log, horizon_s):
        z = step_of[st.t_start_s]
        end = int(np.searchsorted(log.t_s, st.t_end_s - 1e-9 * log.dt_s))
        if int(zero_start[z]) in answered or pnr[z:end].any():
            continue
        n = _counterfactual_no_return(log, z, horizon_s, decel_mps2, moving_mps)
        if n is not None:
            pre.append(float(log.t_s[z] - log.t_s[n]))
    return NoReturnReactions(tuple(reached), tuple(pre), missed)


def overspeed_steps(log: RunLog, eps: float = 1e-9) -> int:
    """Steps whose output exceeded the request in magnitude or flipped its sign (must be 0)."""
    g, r = log.gated, log.requested
    bad = (np.abs(g) > np.abs(r) + eps) | ((g * r < 0) & (np.abs(g) > eps))
    return int(np.any(bad, axis=1).sum())


def summarize(log: RunLog, horizon_s: float = 5.0, decel_mps2: float = DECEL_MPS2) -> Metrics:
    cols = collisions(log)
    clearance, centre = min_separation(log)
    st = stops(log, horizon_s)
    rt, missed = reaction_times(log, horizon_s)
    slow, _ = reaction_times(log, horizon_s, to="restrict")
    seen = reaction_times(log, horizon_s, onset="in_view")[0] if log.actor_in_view is not None else []
    nr = no_return_reactions(log, horizon_s, decel_mps2)
    return Metrics(
        scenario=log.scenario, seed=log.seed, collisions=len(cols), min_clearance_m=clearance,
        min_centre_distance_m=centre, stop_count=len(st), stopped_time_s=float(sum(s.duration_s for s in st)),
        unnecessary_stops=sum(not s.necessary for s in st), reaction_times_s=tuple(rt), missed_reactions=missed,
        slowdown_reaction_times_s=tuple(slow), seen_reaction_times_s=tuple(seen),
        no_return_reaction_times_s=nr.reached_s, pre_empted_margins_s=nr.pre_empted_s, no_return_missed=nr.missed,
        time_to_finish_s=log.finished_t_s,
        overspeed_steps=overspeed_steps(log))

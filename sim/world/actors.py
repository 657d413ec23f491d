"""Things in the world besides the robot: static objects, scripted walkers, replayed pedestrians.

Every actor answers one question, ``state_at(t_s)``: its true position and velocity at a simulated
time, or None while it is not in the scene. Actors ignore the robot (scripted, not reactive), so a
run is reproducible and a scenario can be timed against the robot's nominal schedule.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Protocol, Sequence

import numpy as np

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class ActorState:
    """The truth about one actor at one instant (world frame, metres, m/s)."""

    name: str
    class_name: str
    radius_m: float
    height_m: float
    position: Vec2
    velocity: Vec2
    appearance: int = 128

    @property
    def speed_mps(self) -> float:
        return math.hypot(*self.velocity)


class Actor(Protocol):
    """Anything with a name, a class and a true state over time."""

    name: str
    class_name: str
    radius_m: float

    def state_at(self, t_s: float) -> Optional[ActorState]:
        """The true state at ``t_s``, or None while the actor is absent."""


#: Footprint radius and height per class (m): a person's shoulders, a chair's seat, a table top.
CLASS_SHAPES: dict[str, tuple[float, float]] = {
    "person": (0.25, 1.7),
    "chair": (0.3, 0.9),
    "bottle": (0.04, 0.25),
    "dining table": (0.6, 0.75),
}


def _shape(class_name: str, radius_m: Optional[float], height_m: Optional[float]) -> tuple[float, float]:
    r0, h0 = CLASS_SHAPES.get(class_name, (0.3, 1.0))
    r = r0 if radius_m is None else float(radius_m)
    h = h0 if height_m is None else float(height_m)
    if not (r > 0 and h > 0 and math.isfinite(r) and math.isfinite(h)):
        raise ValueError(f"radius and height must be positive, got {r}, {h}")
    return r, h


def _appearance(name: str, appearance: Optional[int]) -> int:
    """A stable grey level per actor (its clothing): the sensor's histogram peak centres on it."""
    if appearance is not None:
        if not 0 <= int(appearance) <= 255:
            raise ValueError(f"appearance must be a grey level 0..255, got {appearance}")
        return int(appearance)
    return 40 + sum(ord(c) * (i + 1) for i, c in enumerate(name)) % 180


class StaticObject:
    """An object that never moves (chair, bottle, dining table)."""

    def __init__(self, name: str, class_name: str, position: Vec2, radius_m: Optional[float] = None,
                 height_m: Optional[float] = None, appearance: Optional[int] = None) -> None:
        self.name, self.class_name = name, class_name
        self.radius_m, self.height_m = _shape(class_name, radius_m, height_m)
        self.position = (float(position[0]), float(position[1]))
        self._state = ActorState(name, class_name, self.radius_m, self.height_m, self.position, (0.0, 0.0),
                                 _appearance(name, appearance))

    def state_at(self, t_s: float) -> Optional[ActorState]:
        return self._state


class PathActor:
    """An actor moving along timed keyframes ``(t_s, x, y)``, linearly interpolated.

    Present from the first to the last keyframe. Velocity is the slope of the current segment (a
    repeated position is standing still). Build walks with ``walk``.
    """

    def __init__(self, name: str, class_name: str, keyframes: np.ndarray, radius_m: Optional[float] = None,
                 height_m: Optional[float] = None, appearance: Optional[int] = None) -> None:
        k = np.asarray(keyframes, dtype=float)
        if k.ndim != 2 or k.shape[1] != 3 or len(k) < 2:
            raise ValueError(f"{name}: keyframes must be an (N >= 2, 3) array of t, x, y")
        if not np.all(np.isfinite(k)):
            raise ValueError(f"{name}: keyframes must be finite")
        if np.any(np.diff(k[:, 0]) <= 0):
            raise ValueError(f"{name}: keyframe times must increase strictly")
        self.name, self.class_name = name, class_name
        self.radius_m, self.height_m = _shape(class_name, radius_m, height_m)
        self.keyframes = k
        self.appearance = _appearance(name, appearance)

    @property
    def t_start_s(self) -> float:
        return float(self.keyframes[0, 0])

    @property
    def t_end_s(self) -> float:
        return float(self.keyframes[-1, 0])

    def state_at(self, t_s: float) -> Optional[ActorState]:
        k = self.keyframes
        if t_s < k[0, 0] or t_s > k[-1, 0]:
            return None
        i = int(np.searchsorted(k[:, 0], t_s, side="right")) - 1
        i = min(max(i, 0), len(k) - 2)
        (t0, x0, y0), (t1, x1, y1) = k[i], k[i + 1]
        a = (t_s - t0) / (t1 - t0)
        vx, vy = (x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0)
        return ActorState(self.name, self.class_name, self.radius_m, self.height_m,
                          (float(x0 + a * (x1 - x0)), float(y0 + a * (y1 - y0))), (float(vx), float(vy)),
                          self.appearance)


def walk(start: Vec2, t0_s: float, legs: Sequence[tuple], corner_radius_m: float = 0.0) -> np.ndarray:
    """Keyframes for a walk: from ``start`` at ``t0_s`` through ``legs``.

    Each leg is ``(x, y, speed_mps)`` (walk there) or ``("wait", seconds)`` (stand still). Corners
    between two walking legs are rounded with arcs of ``corner_radius_m`` (people do not turn on the
    spot); speed is constant along a leg and its rounded corner.
    """
    points: list[tuple[float, float, float]] = [(float(start[0]), float(start[1]), 0.0)]  # x, y, speed to here
    waits: dict[int, float] = {}
    for leg in legs:
        if leg[0] == "wait":
            waits[len(points) - 1] = waits.get(len(points) - 1, 0.0) + float(leg[1])
            continue
        x, y, speed = (float(v) for v in leg)
        if not speed > 0:
            raise ValueError(f"walking speed must be positive, got {speed}")
        points.append((x, y, speed))
    path: list[tuple[float, float, float, float]] = [(points[0][0], points[0][1], 0.0, waits.get(0, 0.0))]
    for i in range(1, len(points)):
        x, y, speed = points[i]
        wait = waits.get(i, 0.0)
        nxt = points[i + 1] if i + 1 < len(points) else None
        if corner_radius_m > 0 and nxt is not None and wait == 0.0:
            path.extend(_rounded_corner(path[-1][:2], (x, y), nxt[:2], corner_radius_m, speed))
        else:
            path.append((x, y, speed, wait))
    t = float(t0_s)
    frames = [(t, path[0][0], path[0][1])]
    if path[0][3] > 0:
        t += path[0][3]
        frames.append((t, path[0][0], path[0][1]))
    for (xa, ya, _, _), (x, y, speed, wait) in zip(path, path[1:]):
        d = math.hypot(x - xa, y - ya)
        if d < 1e-9:
            continue
        t += d / speed
        frames.append((t, x, y))
        if wait > 0:
            t += wait
            frames.append((t, x, y))
    return np.array(frames, dtype=float)


def _rounded_corner(a: Vec2, b: Vec2, c: Vec2, radius_m: float, speed: float) -> list:
    """Replace the corner at ``b`` (path a -> b -> c) by an arc tangent to both segments, sampled."""
    u = np.subtract(b, a)
    w = np.subtract(c, b)
    lu, lw = float(np.hypot(*u)), float(np.hypot(*w))
    if lu < 1e-9 or lw < 1e-9:
        return [(b[0], b[1], speed, 0.0)]
    u, w = u / lu, w / lw
    turn = math.atan2(u[0] * w[1] - u[1] * w[0], float(u @ w))
    if abs(turn) < 1e-3:
        return [(b[0], b[1], speed, 0.0)]
    cut = min(radius_m * math.tan(abs(turn) / 2.0), 0.45 * lu, 0.45 * lw)
    r = cut / math.tan(abs(turn) / 2.0)
    p0 = np.asarray(b) - u * cut
    normal = np.array([-u[1], u[0]]) * math.copysign(1.0, turn)
    centre = p0 + normal * r
    start_angle = math.atan2(*(p0 - centre)[::-1])
    n = max(3, int(abs(turn) / math.radians(10)))
    out = []
    for i in range(n + 1):
        ang = start_angle + turn * i / n
        out.append((float(centre[0] + r * math.cos(ang)), float(centre[1] + r * math.sin(ang)), speed, 0.0))
    return out

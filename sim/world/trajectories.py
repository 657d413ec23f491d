"""Pedestrians replayed from a trajectory file (SPEC 9.1 form), placed so that they cross the route.

The file holds one annotation a line, ``frame ped_id x y`` (whitespace separated, ``#`` comments),
time = frame / frame rate. A ``Placement`` rotates, translates and time-shifts a recording into the
world; ``place_crossing`` computes the placement that puts one pedestrian's anchor annotation on a
given point of the robot's route, heading a given way, at a given time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from sim.world.actors import PathActor

Vec2 = tuple[float, float]


def load_trajectories(path: str | Path, frame_rate_hz: float) -> dict[int, np.ndarray]:
    """Read a ``frame ped_id x y`` file into {ped_id: (N, 3) array of t_s, x, y}, sorted by time."""
    if not (math.isfinite(frame_rate_hz) and frame_rate_hz > 0):
        raise ValueError(f"frame rate must be a positive number, got {frame_rate_hz}")
    p = Path(path)
    rows = []
    for lineno, line in enumerate(p.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 4:
            raise ValueError(f"{p}:{lineno}: expected 'frame ped_id x y', got {line!r}")
        try:
            frame, ped, x, y = (float(v) for v in parts)
        except ValueError:
            raise ValueError(f"{p}:{lineno}: not numbers: {line!r}") from None
        if not all(math.isfinite(v) for v in (frame, ped, x, y)):
            raise ValueError(f"{p}:{lineno}: non-finite value in {line!r}")
        rows.append((int(ped), frame / frame_rate_hz, x, y))
    if not rows:
        raise ValueError(f"{p}: no annotations")
    out: dict[int, list] = {}
    for ped, t, x, y in rows:
        out.setdefault(ped, []).append((t, x, y))
    tracks = {}
    for ped, pts in out.items():
        a = np.array(sorted(pts), dtype=float)
        keep = np.concatenate(([True], np.diff(a[:, 0]) > 0))  # a duplicated frame keeps its first row
        tracks[ped] = a[keep]
    return tracks


@dataclass(frozen=True)
class Placement:
    """World = R(rotation) * file + translation; world time = file time + time shift."""

    rotation_rad: float = 0.0
    translation: Vec2 = (0.0, 0.0)
    time_shift_s: float = 0.0

    def apply(self, track: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        out = np.empty_like(track)
        out[:, 0] = track[:, 0] + self.time_shift_s
        out[:, 1] = c * track[:, 1] - s * track[:, 2] + self.translation[0]
        out[:, 2] = s * track[:, 1] + c * track[:, 2] + self.translation[1]
        return out


def heading_at(track: np.ndarray, index: int, window_s: float = 1.0) -> float:
    """Direction of travel around annotation ``index`` (over about ``window_s``), radians."""
    t = track[:, 0]
    lo = int(np.searchsorted(t, t[index] - window_s / 2, side="left"))
    hi = int(np.searchsorted(t, t[index] + window_s / 2, side="right")) - 1
    lo, hi = min(lo, index), max(hi, index)
    if hi == lo:
        lo, hi = max(0, index - 1), min(len(track) - 1, index + 1)
    d = track[hi, 1:] - track[lo, 1:]
    if float(np.hypot(*d)) < 1e-6:
        raise ValueError("the pedestrian does not move around the anchor; pick another anchor")
    return math.atan2(d[1], d[0])


def place_crossing(track: np.ndarray, point: Vec2, time_s: float, heading_rad: float,
                   anchor_index: Optional[int] = None) -> Placement:
    """The placement that puts annotation ``anchor_index`` (default: the middle one) at ``point``
    at ``time_s``, moving along ``heading_rad`` there."""
    i = len(track) // 2 if anchor_index is None else int(anchor_index)
    if not 0 <= i < len(track):
        raise ValueError(f"anchor index {i} outside the track (0..{len(track) - 1})")
    rot = heading_rad - heading_at(track, i)
    c, s = math.cos(rot), math.sin(rot)
    x, y = track[i, 1], track[i, 2]
    tx, ty = point[0] - (c * x - s * y), point[1] - (s * x + c * y)
    return Placement(rot, (float(tx), float(ty)), float(time_s - track[i, 0]))


def replay_actor(name: str, track: np.ndarray, placement: Placement = Placement(),
                 class_name: str = "person", **shape) -> PathActor:
    """A recorded pedestrian as an actor: present between its first and last annotation, linearly
    interpolated (velocity = the slope between annotations)."""
    if len(track) < 2:
        raise ValueError(f"{name}: a track needs at least 2 annotations")
    return PathActor(name, class_name, placement.apply(np.asarray(track, dtype=float)), **shape)

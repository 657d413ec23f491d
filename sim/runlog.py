"""The record of one simulated run: per-step truth, commands and supervisor state (metrics' input).

Arrays are indexed by step. Actor arrays are (steps, actors, 2) with NaN where an actor is absent.
The log is plain data (numpy arrays, strings), so metrics are pure functions over it and a log can
be written to JSON and read back for review.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np


@dataclass
class RunLog:
    scenario: str
    seed: int
    dt_s: float
    robot_radius_m: float
    t_s: np.ndarray                 # (N,)
    robot: np.ndarray               # (N, 5): true x, y, yaw, v_mps, w_radps
    requested: np.ndarray           # (N, 2): the navigator's v, w
    gated: np.ndarray               # (N, 2): the supervisor's output v, w (what the base was sent)
    state: list[str]                # (N,): supervisor state after the step's call ("" if none)
    actor_names: list[str]
    actor_classes: list[str]
    actor_radii_m: np.ndarray       # (M,)
    actor_pos: np.ndarray           # (N, M, 2), NaN where absent
    actor_vel: np.ndarray           # (N, M, 2), NaN where absent
    odom: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (N, 3): odometry x, y, yaw
    frame_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # delivery time of each camera frame
    frame_tokens: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # tokens per frame
    finished_t_s: Optional[float] = None
    actor_in_view: Optional[np.ndarray] = None  # (N, M) bool: centre inside the camera's view and range

    def __post_init__(self) -> None:
        n, m = len(self.t_s), len(self.actor_names)
        shapes = {"robot": (n, 5), "requested": (n, 2), "gated": (n, 2), "actor_pos": (n, m, 2),
                  "actor_vel": (n, m, 2), "actor_radii_m": (m,)}
        for name, shape in shapes.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"RunLog.{name}: expected shape {shape}, got {got}")
        if self.actor_in_view is not None and np.shape(self.actor_in_view) != (n, m):
            raise ValueError(f"RunLog.actor_in_view: expected shape {(n, m)}, got {np.shape(self.actor_in_view)}")
        if len(self.state) != n or len(self.actor_classes) != m:
            raise ValueError("RunLog: state needs one entry per step, actor_classes one per actor")

    @property
    def steps(self) -> int:
        return len(self.t_s)

    def to_dict(self) -> dict:
        out = {}
        for k, v in vars(self).items():
            if isinstance(v, np.ndarray) and v.dtype == bool:
                out[k] = v.tolist()
                continue
            out[k] = np.where(np.isnan(v), None, v).tolist() if isinstance(v, np.ndarray) and v.dtype.kind == "f" \
                else (v.tolist() if isinstance(v, np.ndarray) else v)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "RunLog":
        n, m = len(d["t_s"]), len(d["actor_names"])
        shapes = {"t_s": (n,), "robot": (n, 5), "requested": (n, 2), "gated": (n, 2), "actor_radii_m": (m,),
                  "odom": (-1, 3), "frame_t_s": (-1,), "actor_pos": (n, m, 2), "actor_vel": (n, m, 2)}
        kw = dict(d)
        for k, shape in shapes.items():
            kw[k] = np.array(d[k], dtype=float).reshape(shape)
        kw["frame_tokens"] = np.array(d["frame_tokens"], dtype=int)
        if d.get("actor_in_view") is not None:
            kw["actor_in_view"] = np.array(d["actor_in_view"], dtype=bool).reshape(n, m)
        return cls(**kw)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()))

    @classmethod
    def load(cls, path: str | Path) -> "RunLog":
        return cls.from_dict(json.loads(Path(path).read_text()))

"""The config as a ROS 2 params file (``ros__parameters``), for ``--ros-args --params-file FILE`` and a launch file.

One parameter per setting, nested by section: rcl reads ``{supervisor: {resume_hold_s: 1.0}}`` as the
parameter ``supervisor.resume_hold_s``, the name ``supervisor/ros/ros_params.py`` declares. A setting with no
value (an unset ``detector.model_path``, an empty list) is left out: rcl's parser has no null or empty
list, and a left-out setting keeps the config's value. ROS-free, so ``deepspatial config`` works without ROS.
"""
from __future__ import annotations

from typing import Any

import yaml

from supervisor.config import Config

#: Every node of the process: the supervisor, the perception node, and either alone under ``--only``.
ALL_NODES = "/**"


def _prune(tree: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            v = _prune(v)
        if v is None or v == [] or v == {}:
            continue
        out[k] = list(v) if isinstance(v, tuple) else v
    return out


def ros_params(cfg: Config, node: str = ALL_NODES, use_sim_time: bool = False) -> dict[str, Any]:
    """``{node: {"ros__parameters": {...}}}`` for ``cfg``; ``use_sim_time`` is written too, to be switched."""
    return {node: {"ros__parameters": {"use_sim_time": use_sim_time, **_prune(cfg.model_dump())}}}


def dump(cfg: Config, node: str = ALL_NODES, use_sim_time: bool = False) -> str:
    header = ("# DeepSpatial as ROS 2 parameters: deepspatial run --ros-args --params-file THIS_FILE\n"
              "# (written by `deepspatial config --ros-params`; which settings are live: README, Configuration)\n")
    return header + yaml.safe_dump(ros_params(cfg, node, use_sim_time), sort_keys=False)

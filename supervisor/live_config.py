"""Live config changes: validate, let every part build what it needs, then swap, or change nothing.

``ConfigListeners`` is that protocol, shared by ``SupervisorService.apply_config`` and by ``LiveConfig``:
the config holder of a process with no supervisor service (``deepspatial run --only perception``), whose
node parameters can still change (supervisor/ros/ros_params.py).
"""
from __future__ import annotations

import threading
from typing import Callable, Optional

from supervisor.config import Config, ConfigError, merge

#: ``prepare(new)`` builds from ``new`` and returns a ``commit()`` (or None); a ValueError/TypeError refuses it.
Prepare = Callable[[Config], Optional[Callable[[], None]]]


class ConfigListeners:
    def __init__(self) -> None:
        self._prepares: list[Prepare] = []
        self._lock = threading.Lock()

    def add(self, prepare: Prepare) -> None:
        with self._lock:
            self._prepares.append(prepare)

    def prepare(self, new: Config) -> Callable[[], None]:
        """Every listener's preparation for ``new`` (ConfigError if one refuses); call the result to swap."""
        with self._lock:
            prepares = list(self._prepares)
        commits = []
        for prepare in prepares:
            try:
                commits.append(prepare(new))
            except (ValueError, TypeError) as err:
                raise ConfigError(f"config not applied: {err}") from None

        def commit() -> None:
            for c in commits:
                if c is not None:
                    c()
        return commit


class LiveConfig:
    """The config of a process without a ``SupervisorService``: the same face (config, listeners, apply)."""

    def __init__(self, cfg: Config) -> None:
        self._config = cfg
        self._lock = threading.RLock()   # a listener's prepare reads config() while apply_config holds it
        self._listeners = ConfigListeners()

    def config(self) -> Config:
        with self._lock:
            return self._config

    def add_config_listener(self, prepare: Prepare) -> None:
        self._listeners.add(prepare)

    def apply_config(self, patch: dict) -> Config:
        with self._lock:
            new = merge(self._config, patch)  # raises ConfigError naming the key
            self._listeners.prepare(new)()
            self._config = new
            return new

"""Live config changes: validate, refuse what only a restart may change, let every part build what it needs,
then swap, or change nothing.

``check_runtime_change`` is the live-config contract (README: Configuration): a change to a restart-only
setting, or one that weakens supervision (``supervisor.config.LIVENESS`` says which direction is safe), is a
``ConfigRefused`` naming the keys. ``ConfigListeners`` is the prepare/commit protocol, shared by
``SupervisorService.apply_config`` and by ``LiveConfig``: the config holder of a process with no supervisor
service (``deepspatial run --only perception``), whose node parameters can still change
(supervisor/ros/ros_params.py).
"""
from __future__ import annotations

import logging
import threading
from typing import Any, Callable, Optional

from supervisor.config import Config, ConfigError, ConfigRefused, flatten, liveness, merge

#: ``prepare(new)`` builds from ``new`` and returns a ``commit()`` (or None); a ValueError/TypeError refuses it.
Prepare = Callable[[Config], Optional[Callable[[], None]]]


def changed_keys(old: Config, new: Config) -> dict[str, dict[str, Any]]:
    """``{"a.b": {"from": 1, "to": 2}}`` for every setting that differs."""
    a, b = flatten(old.model_dump()), flatten(new.model_dump())
    return {k: {"from": a.get(k), "to": b.get(k)} for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


def check_runtime_change(old: Config, new: Config) -> dict[str, dict[str, Any]]:
    """The changes from ``old`` to ``new`` while running; ConfigRefused when one needs a restart or weakens."""
    changed = changed_keys(old, new)
    restart = [k for k in changed if not liveness(k).live]
    if restart:
        raise ConfigRefused("; ".join(f"{k}: cannot change while running, only at a restart (restart with the "
                                      "new config)" for k in restart), tuple(restart))
    weak = [k for k, c in changed.items() if liveness(k).weakens(c["from"], c["to"])]
    if weak:
        raise ConfigRefused("; ".join(f"{k}: {changed[k]['from']!r} -> {changed[k]['to']!r} weakens supervision: "
                                      "needs a restart with the new config" for k in weak), tuple(weak))
    return changed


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

    def apply_config(self, patch: dict, source: str = "local") -> Config:
        """``source`` names who asked: logged, as this holder has no event log."""
        with self._lock:
            new = merge(self._config, patch)  # raises ConfigError naming the key
            changed = check_runtime_change(self._config, new)
            self._listeners.prepare(new)()
            self._config = new
        logging.getLogger(__name__).info("config changed by %s: %s", source, ", ".join(changed) or "nothing")
        return new

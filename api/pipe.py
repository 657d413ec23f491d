"""The words the API's parent (api/process.py) and child (api/child.py) say over their two pipes, once.

Both pipes carry pickled tuples whose first item is one of these words. The snapshot pipe, parent -> child:
``(INIT, {settings, token, events_path})`` once, then ``(SNAPSHOT, {status, scene?, config?, at})`` at
``SNAPSHOT_HZ`` and ``(STOP, None)`` at the end; child -> parent: ``(READY, port)`` or ``(ERROR, text)``.
The call pipe, child -> parent: ``(call, argument)``; parent -> child: ``(reply, value, snapshot)``.
"""
from __future__ import annotations

import enum


class Down(str, enum.Enum):
    """Parent -> child on the snapshot pipe."""

    INIT = "init"
    SNAPSHOT = "snapshot"
    STOP = "stop"


class Up(str, enum.Enum):
    """Child -> parent on the snapshot pipe: how the start went."""

    READY = "ready"
    ERROR = "error"


class Call(str, enum.Enum):
    """Child -> parent on the call pipe: the mutations the real supervisor answers."""

    APPLY_CONFIG = "apply_config"
    RESET = "reset"


class Reply(str, enum.Enum):
    """Parent -> child on the call pipe: how a call went."""

    OK = "ok"
    CONFIG_ERROR = "config_error"
    CONFIG_REFUSED = "config_refused"  # valid, but not while running (restart-only or weakening)
    ERROR = "error"

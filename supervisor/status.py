"""What the supervisor reports about itself: one frozen, typed snapshot (``Status``) and its one JSON form.

``SupervisorService.status()`` builds it under the service lock; the ROS node's diagnostics, the REST API
(in-process or in its own process, where it travels pickled), the metrics and the demo read it by attribute.
``status_json`` is the only serialisation: GET /status, the live stream and the dashboard see that shape.
The nested health blocks (the event log's, the recorder's, the last transition) stay the plain dicts their
owners report: each is read as a whole and only ever shown.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Optional

from policies.base import Decision


@dataclass(frozen=True)
class InputStatus:
    """One input stream (camera, odom, commands): age of its newest stamp, smoothed rate, count, lead."""

    age_s: Optional[float] = None
    rate_hz: Optional[float] = None
    count: int = 0
    ahead_s: Optional[float] = None  # stamped ahead of the supervisor's clock by this much (None: not ahead)


@dataclass(frozen=True)
class Status:
    """The supervisor now. Field order is the JSON's key order (README, the dashboard)."""

    state: str
    state_since_s: Optional[float] = None
    time_in_state_s: float = 0.0
    robot: Optional[dict] = None              # the latest odometry pose: stamp_s, x, y, yaw, v_mps, w_radps
    latched: bool = False
    policy: str = ""
    decision: Decision = field(default_factory=lambda: Decision.go("no decision yet"))
    decision_counts: dict[str, int] = field(default_factory=dict)
    inputs_fresh: bool = False
    failure: Optional[str] = None
    inputs: dict[str, InputStatus] = field(default_factory=dict)
    egomotion: dict[str, float] = field(default_factory=dict)
    frame_timings_ms: dict[str, float] = field(default_factory=dict)
    dropped_frames: int = 0
    invalid_commands: int = 0
    open_episodes: int = 0
    last_transition: Optional[dict] = None    # supervisor.machine.Transition.as_dict()
    events: dict[str, Any] = field(default_factory=dict)       # the event log's health
    recordings: dict[str, Any] = field(default_factory=dict)   # the episode recorder's health
    coverage: dict[str, Any] = field(default_factory=dict)     # where no camera sees (supervisor/coverage.py)
    #: Age of the snapshot served, where the API serves from its own process (api/child.py); None in-process.
    snapshot_age_s: Optional[float] = None

    @property
    def last_reason(self) -> str:
        """Why the supervisor is in its state ("" before the first transition)."""
        return (self.last_transition or {}).get("reason", "")


#: Before the API process has its first snapshot: nothing known, and /ready says the supervisor is not answering.
UNKNOWN = Status(state="unknown")


def status_json(st: Status) -> dict:
    """``st`` as the JSON object GET /status serves (``snapshot_age_s`` only where the API has one)."""
    out = {f.name: getattr(st, f.name) for f in dataclasses.fields(st)}
    out.update(robot=dict(st.robot) if st.robot is not None else None, decision=st.decision.as_dict(),
               decision_counts=dict(st.decision_counts),
               inputs={k: dataclasses.asdict(v) for k, v in st.inputs.items()},
               egomotion=dict(st.egomotion), frame_timings_ms=dict(st.frame_timings_ms),
               last_transition=dict(st.last_transition) if st.last_transition is not None else None,
               events=dict(st.events), recordings=dict(st.recordings),
               coverage={**st.coverage, "cameras": {k: dict(v) for k, v in st.coverage.get("cameras", {}).items()}})
    if st.snapshot_age_s is None:
        del out["snapshot_age_s"]
    return out

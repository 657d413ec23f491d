"""The cmd_vel gate: (state, decision, input command) -> output command. Pure, one comparison per component.

Per state: ``clear`` passes the command; ``slowing`` scales it by the decision's ``speed_scale``;
``starting``, ``stopped``, ``holding`` (a stop just cleared, not yet released) and ``fault`` output exactly
zero. A NaN or inf in any component zeroes all six (fail closed). Whatever the state, each output component
is the input scaled by a factor in [0, 1], and the more restrictive of (scaled, input) wins by one magnitude
comparison (Nav2's ``safe_vel < req_vel``), so the output never exceeds the input and never flips sign.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Sequence

from policies.base import Action, Decision
from supervisor.machine import State


@dataclass(frozen=True)
class Command:
    """The six components of a geometry_msgs/Twist (m/s, rad/s), body frame."""

    linear_x: float = 0.0
    linear_y: float = 0.0
    linear_z: float = 0.0
    angular_x: float = 0.0
    angular_y: float = 0.0
    angular_z: float = 0.0

    @classmethod
    def from_tuple(cls, values: Sequence[float]) -> "Command":
        if len(values) != 6:
            raise ValueError(f"a command has 6 components, got {len(values)}")
        return cls(*(float(v) for v in values))

    def as_tuple(self) -> tuple[float, ...]:
        # by hand: dataclasses.astuple deep-copies every field, 15 us a call on the gate's path
        return (self.linear_x, self.linear_y, self.linear_z, self.angular_x, self.angular_y, self.angular_z)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in self.as_tuple())

    def as_dict(self) -> dict:
        """JSON-ready: non-finite components become None (JSON has no NaN)."""
        return {f.name: (v if math.isfinite(v) else None) for f, v in zip(fields(self), self.as_tuple())}


ZERO = Command()

#: States whose output is exactly zero whatever the decision.
ZERO_STATES = frozenset({State.STARTING, State.STOPPED, State.HOLDING, State.FAULT})


def scale_for(state: State, decision: Decision) -> float:
    """The factor in [0, 1] the state allows: 1 in clear, the decision's speed scale in slowing, else 0."""
    if state is State.CLEAR:
        return 1.0
    if state is State.SLOWING:
        s = decision.speed_scale if decision.action is not Action.STOP else 0.0
        return s if 0.0 <= s <= 1.0 else 0.0  # NaN fails both comparisons -> 0
    return 0.0


def gate(state: State, decision: Decision, cmd: Command) -> Command:
    """The output command for ``cmd`` in ``state`` under ``decision`` (see the module docstring)."""
    if state in ZERO_STATES or not cmd.is_finite():
        return ZERO
    s = scale_for(state, decision)
    if s == 0.0:
        return ZERO
    out = []
    for v in cmd.as_tuple():
        limited = v * s
        # most restrictive wins: one comparison of magnitudes
        out.append(limited if abs(limited) < abs(v) else v)
    return Command(*out)

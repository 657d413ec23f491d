"""The supervisor state machine (SPEC 4), a declared table run by the ``transitions`` library.

States: ``starting`` (no valid input yet), ``clear`` (pass), ``slowing`` (scale), ``stopped`` (a stop
decision holds), ``holding`` (the stop cleared; wait ``resume_hold_s`` and ``release_cycles`` clear cycles),
``fault`` (an input stale or failed). The gate (supervisor/gate.py) maps each state to an output command.

One trigger, ``cycle``, is fired per perception cycle (``step``) and per watchdog tick (``tick``); its rows
are tried in table order and the first whose guards hold is taken, so the table is also the priority
(faults first). ``operator_reset`` leaves a latched fault. Debounce: a stop needs ``trigger_cycles``
consecutive stop decisions lasting ``trigger_min_s`` since the last decision that was not a stop (frame
stamps: at 15 Hz one frame is enough, at 30 Hz it takes two, so a camera twice as fast does not give noise
twice the chances); ``slowing`` returns to ``clear`` after ``release_cycles`` continue decisions;
``holding`` releases after ``release_cycles`` non-stop cycles counted in ``holding`` AND ``resume_hold_s``
spent there. Every transition becomes a ``Transition`` record (from, to, reason, stamp) handed to the
injected listener from one ``after_state_change`` hook.
"""
from __future__ import annotations

import enum
import logging
import time
import types
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

from transitions import Machine

from policies.base import Action, Decision
from supervisor.config import SupervisorConfig

log = logging.getLogger(__name__)


class State(enum.Enum):
    STARTING = "starting"
    CLEAR = "clear"
    SLOWING = "slowing"
    STOPPED = "stopped"
    HOLDING = "holding"
    FAULT = "fault"


@dataclass(frozen=True)
class Transition:
    """One state change: where from, where to, why, and when (the injected clock's seconds)."""

    source: State
    dest: State
    reason: str
    stamp_s: float
    trigger: str = "cycle"

    def as_dict(self) -> dict:
        return {"from": self.source.value, "to": self.dest.value, "reason": self.reason,
                "stamp_s": self.stamp_s, "trigger": self.trigger}


class Row(NamedTuple):
    """One line of the table: trigger, sources, destination, guards that must hold (plain functions)."""

    trigger: str
    sources: tuple[State, ...]
    dest: State
    guards: tuple[Callable, ...]


_RUNNING = (State.STARTING, State.CLEAR, State.SLOWING, State.STOPPED, State.HOLDING)


class SupervisorMachine:
    """Debounced, watchdogged decision state; feed it with ``step`` (a decision) and ``tick`` (time only)."""

    def __init__(self, config: Optional[SupervisorConfig] = None, *, clock: Callable[[], float] = time.monotonic,
                 listener: Optional[Callable[[Transition], None]] = None) -> None:
        self.config = config or SupervisorConfig()
        self._clock = clock
        self._listener = listener
        self.decision = Decision.go("no decision yet")
        self._slow_decision: Optional[Decision] = None
        self.perception_age_s: Optional[float] = None
        self.odom_age_s: Optional[float] = None
        self.failure: Optional[str] = None
        self.latched = False
        self._latch = True   # whether a fault entered in this cycle latches (see ``tick``)
        self.stop_streak = self.restrict_streak = self.go_streak = 0
        self._decision_s: Optional[float] = None   # the newest decision's stamp
        self._not_stop_s: Optional[float] = None   # the newest decision that was not a stop
        self._go_s: Optional[float] = None         # the newest continue decision
        self.hold_cycles = 0
        self.state_since_s = clock()
        self.history: list[Transition] = []  # the last few, for status; the event log keeps them all
        self._machine = Machine(
            model=self, states=State, initial=State.STARTING, auto_transitions=False, send_event=True,
            ignore_invalid_triggers=True, after_state_change=self._after_state_change,
            transitions=[
                {"trigger": r.trigger, "source": list(r.sources), "dest": r.dest,
                 "conditions": [types.MethodType(g, self) for g in r.guards]}
                for r in self.TABLE
            ],
        )

    # ---- inputs -----------------------------------------------------------------------------------------

    def step(self, decision: Decision, perception_age_s: Optional[float], odom_age_s: Optional[float],
             failure: Optional[str] = None, stamp_s: Optional[float] = None) -> State:
        """One perception cycle: a new decision, the inputs' ages (None = never received) and the frame's
        stamp (None: the clock's now)."""
        self.decision = decision
        a = decision.action
        self._decision_s = self._clock() if stamp_s is None else float(stamp_s)
        if a is not Action.STOP:
            self._not_stop_s = self._decision_s
        if a is Action.CONTINUE:
            self._go_s = self._decision_s
        if a is Action.SLOW:
            self._slow_decision = decision
        self.stop_streak = self.stop_streak + 1 if a is Action.STOP else 0
        self.restrict_streak = self.restrict_streak + 1 if a is not Action.CONTINUE else 0
        self.go_streak = self.go_streak + 1 if a is Action.CONTINUE else 0
        if self.state is State.HOLDING:
            self.hold_cycles = self.hold_cycles + 1 if a is not Action.STOP else 0
        return self.tick(perception_age_s, odom_age_s, failure)

    @property
    def gate_decision(self) -> Decision:
        """The decision the gate applies: in ``slowing``, the last slow decision holds until release, so
        the continue cycles that debounce the release do not already pass full speed."""
        if self.state is State.SLOWING and self.decision.action is Action.CONTINUE and self._slow_decision:
            return self._slow_decision
        return self.decision

    def tick(self, perception_age_s: Optional[float], odom_age_s: Optional[float],
             failure: Optional[str] = None, *, latch: bool = True) -> State:
        """A watchdog look: new ages (and an optional failure text), no new decision, no cycle counted.
        ``latch=False``: a fault entered now does not latch (``latch_faults``) and the latch stays as it was
        (an activation's wait for fresh inputs is not a fault an operator must clear)."""
        self.perception_age_s, self.odom_age_s, self.failure = perception_age_s, odom_age_s, failure
        self._latch = latch
        try:
            self.cycle()
        finally:
            self._latch = True
        return self.state

    def configure(self, config: SupervisorConfig) -> None:
        """A live config change: the new timeouts and debounce apply from the next cycle on."""
        self.config = config

    @property
    def last_transition(self) -> Optional[Transition]:
        """The newest state change, or None before the first."""
        return self.history[-1] if self.history else None

    def reset(self, perception_age_s: Optional[float] = None, odom_age_s: Optional[float] = None) -> bool:
        """The operator's explicit reset of a fault (required when ``latch_faults``). True if it left fault."""
        if perception_age_s is not None or odom_age_s is not None:
            self.perception_age_s, self.odom_age_s, self.failure = perception_age_s, odom_age_s, None
        if self.state is not State.FAULT:
            return False
        self.operator_reset()
        return self.state is not State.FAULT

    # ---- guards (boolean methods; the table refers to them) ---------------------------------------------

    def _stale_reason(self) -> Optional[str]:
        c = self.config
        for name, age, limit in (("perception", self.perception_age_s, c.perception_timeout_s),
                                 ("odometry", self.odom_age_s, c.odom_timeout_s)):
            if age is not None and age > limit:
                return f"{name} stale: {age:.3f} s > {limit:g} s"
        return None

    def faulted(self, event=None) -> bool:
        """A failure was reported, or an input that was once received is older than its timeout."""
        return self.failure is not None or self._stale_reason() is not None

    def inputs_fresh(self, event=None) -> bool:
        """Both inputs received and within their timeouts, and no failure reported."""
        c = self.config
        return (self.failure is None and self.perception_age_s is not None and self.odom_age_s is not None
                and self.perception_age_s <= c.perception_timeout_s and self.odom_age_s <= c.odom_timeout_s)

    def not_latched(self, event=None) -> bool:
        return not self.latched

    def stop_decided(self, event=None) -> bool:
        return self.decision.action is Action.STOP

    def slow_decided(self, event=None) -> bool:
        return self.decision.action is Action.SLOW

    def go_decided(self, event=None) -> bool:
        return self.decision.action is Action.CONTINUE

    def stop_cleared(self, event=None) -> bool:
        return self.decision.action is not Action.STOP

    def stop_confirmed(self, event=None) -> bool:
        """``trigger_cycles`` consecutive stop decisions, lasting ``trigger_min_s``."""
        return self.stop_streak >= self.config.trigger_cycles and self._lasted(self._not_stop_s)

    def slow_confirmed(self, event=None) -> bool:
        """The decision is slow after ``trigger_cycles`` consecutive restricting (slow or stop) decisions,
        lasting ``trigger_min_s``."""
        return (self.slow_decided() and self.restrict_streak >= self.config.trigger_cycles
                and self._lasted(self._go_s))

    def _lasted(self, since_s: Optional[float]) -> bool:
        """The run of decisions since ``since_s`` (the last one unlike them; None: there was none) has lasted
        ``trigger_min_s``. A stamp before ``since_s`` (the clock went back) counts as lasted: a stale stamp
        must never hold a stop back."""
        if since_s is None:
            return True
        lasted_s = self._decision_s - since_s
        return lasted_s < 0.0 or lasted_s >= self.config.trigger_min_s - 1e-9

    def go_confirmed(self, event=None) -> bool:
        """``release_cycles`` consecutive continue decisions (slowing -> clear)."""
        return self.go_streak >= self.config.release_cycles

    def hold_done(self, event=None) -> bool:
        """``release_cycles`` non-stop cycles in holding and ``resume_hold_s`` spent there."""
        held_s = self._clock() - self.state_since_s
        return self.hold_cycles >= self.config.release_cycles and held_s >= self.config.resume_hold_s

    # ---- the table: order is priority (first matching row wins) -----------------------------------------

    TABLE: tuple[Row, ...] = (
        Row("cycle", _RUNNING, State.FAULT, (faulted,)),
        Row("cycle", (State.STARTING,), State.STOPPED, (inputs_fresh, stop_decided)),
        Row("cycle", (State.STARTING,), State.SLOWING, (inputs_fresh, slow_decided)),
        Row("cycle", (State.STARTING,), State.CLEAR, (inputs_fresh, go_decided)),
        Row("cycle", (State.CLEAR, State.SLOWING, State.HOLDING), State.STOPPED, (stop_confirmed,)),
        Row("cycle", (State.CLEAR,), State.SLOWING, (slow_confirmed,)),
        Row("cycle", (State.SLOWING,), State.CLEAR, (go_confirmed,)),
        Row("cycle", (State.STOPPED,), State.HOLDING, (stop_cleared,)),
        Row("cycle", (State.HOLDING,), State.CLEAR, (hold_done, go_decided)),
        Row("cycle", (State.HOLDING,), State.SLOWING, (hold_done, slow_decided)),
        Row("cycle", (State.FAULT,), State.STOPPED, (inputs_fresh, not_latched, stop_decided)),
        Row("cycle", (State.FAULT,), State.HOLDING, (inputs_fresh, not_latched)),
        Row("operator_reset", (State.FAULT,), State.STOPPED, (inputs_fresh, stop_decided)),
        Row("operator_reset", (State.FAULT,), State.HOLDING, (inputs_fresh,)),
    )

    # ---- the one hook -------------------------------------------------------------------------------------

    def _reason(self, source: State, dest: State, trigger: str) -> str:
        d, c = self.decision, self.config
        if dest is State.FAULT:
            return self.failure or self._stale_reason() or "inputs failed"
        if trigger == "operator_reset":
            return f"reset by operator; inputs fresh; {d.action.value}: {d.reason}"
        if source is State.FAULT:
            return f"inputs back; {d.action.value}: {d.reason}"
        if source is State.STARTING:
            return f"inputs ready; {d.action.value}: {d.reason}"
        if dest is State.STOPPED:
            return f"stop: {d.reason}"
        if dest is State.SLOWING:
            return f"slow x{d.speed_scale:.2f}: {d.reason}"
        if dest is State.HOLDING:
            return f"stop cleared ({d.reason}); holding {c.resume_hold_s:g} s and {c.release_cycles} cycles"
        if source is State.HOLDING:
            return f"released after {self.hold_cycles} clear cycles and {self._clock() - self.state_since_s:.2f} s"
        return f"{self.go_streak} continue cycles: {d.reason}"

    def _after_state_change(self, event) -> None:
        source, dest, trigger = State[event.transition.source], self.state, event.event.name
        now = self._clock()
        rec = Transition(source, dest, self._reason(source, dest, trigger), now, trigger)
        self.state_since_s = now
        if dest is State.HOLDING:
            self.hold_cycles = 0
        if dest is State.FAULT:
            if self._latch:
                self.latched = self.config.latch_faults
        elif trigger == "operator_reset":
            self.latched = False
        self.history = (self.history + [rec])[-20:]
        log.info("supervisor %s -> %s: %s", source.value, dest.value, rec.reason)
        if self._listener is not None:
            try:
                self._listener(rec)
            except Exception:  # the event log must never break the control path
                log.exception("transition listener failed")


def mermaid() -> str:
    """A Mermaid ``stateDiagram-v2`` generated from ``SupervisorMachine.TABLE`` (for the README)."""
    lines = ["stateDiagram-v2", f"    [*] --> {State.STARTING.value}"]
    for r in SupervisorMachine.TABLE:
        guards = "[" + ", ".join(g.__name__ for g in r.guards) + "]"
        label = guards if r.trigger == "cycle" else f"{r.trigger} {guards}"
        for s in r.sources:
            lines.append(f"    {s.value} --> {r.dest.value}: {label}")
    return "\n".join(lines) + "\n"

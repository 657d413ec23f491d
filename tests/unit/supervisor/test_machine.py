"""The supervisor state machine, edge by edge, with an injected clock."""
import itertools

import pytest

from policies.base import Decision
from supervisor.config import SupervisorConfig
from supervisor.machine import State, SupervisorMachine, Transition, mermaid

GO, STOP, SLOW = Decision.go("clear"), Decision.stop("collision predicted", 3, 1.0), Decision.slow("ttc", 0.5)
FRESH = (0.1, 0.1)


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def machine(**cfg):
    clock, seen = Clock(), []
    m = SupervisorMachine(SupervisorConfig(**cfg), clock=clock, listener=seen.append)
    return m, clock, seen


_FRAMES = itertools.count(1)


def drive(m, decision, n=1, ages=FRESH):
    """``n`` perception frames of ``decision`` at 15 Hz stamps (the clock stays: time in holding is the
    test's to move)."""
    for _ in range(n):
        m.step(decision, *ages, stamp_s=next(_FRAMES) / 15.0)
    return m.state


def into(state, **cfg):
    """A machine brought into ``state`` by ordinary inputs."""
    m, clock, seen = machine(**cfg)
    if state is State.STARTING:
        return m, clock, seen
    if state is State.FAULT:
        drive(m, GO)
        drive(m, GO, ages=(9.0, 0.1))
    elif state is State.CLEAR:
        drive(m, GO)
    elif state is State.SLOWING:
        drive(m, SLOW)
    elif state is State.STOPPED:
        drive(m, STOP)
    elif state is State.HOLDING:
        drive(m, STOP)
        drive(m, GO)
    assert m.state is state
    return m, clock, seen


# ---- starting ------------------------------------------------------------------------------------------

def test_starting_waits_for_both_inputs():
    m, _, seen = machine()
    assert drive(m, GO, ages=(None, None)) is State.STARTING
    assert drive(m, GO, ages=(0.1, None)) is State.STARTING
    assert seen == []


@pytest.mark.parametrize("decision, dest", [(GO, State.CLEAR), (SLOW, State.SLOWING), (STOP, State.STOPPED)])
def test_starting_to_decision_state_when_inputs_ready(decision, dest):
    m, _, seen = machine()
    assert drive(m, decision) is dest
    assert seen[-1].source is State.STARTING and "inputs ready" in seen[-1].reason


def test_starting_to_fault_when_a_received_input_goes_stale():
    m, _, seen = machine()
    assert drive(m, GO, ages=(0.7, None)) is State.FAULT
    assert "perception stale: 0.700 s > 0.5 s" in seen[-1].reason


# ---- every running state -> fault ----------------------------------------------------------------------

@pytest.mark.parametrize("state", [State.CLEAR, State.SLOWING, State.STOPPED, State.HOLDING])
@pytest.mark.parametrize("ages, text", [((0.6, 0.1), "perception stale"), ((0.1, 0.6), "odometry stale")])
def test_running_state_to_fault_on_stale_input(state, ages, text):
    m, _, seen = into(state)
    assert drive(m, GO, ages=ages) is State.FAULT
    assert seen[-1].source is state and text in seen[-1].reason


def test_failure_text_faults_and_is_the_reason():
    m, _, seen = into(State.CLEAR)
    m.tick(*FRESH, failure="policy raised ZeroDivisionError")
    assert m.state is State.FAULT and seen[-1].reason == "policy raised ZeroDivisionError"


def test_timeouts_are_inclusive_limits():
    m, _, _ = into(State.CLEAR, perception_timeout_s=0.5)
    assert drive(m, GO, ages=(0.5, 0.5)) is State.CLEAR


# ---- clear / slowing / stopped / holding ---------------------------------------------------------------

def test_clear_to_stopped_after_trigger_cycles():
    m, _, _ = into(State.CLEAR, trigger_cycles=3)
    assert drive(m, STOP, 2) is State.CLEAR
    assert drive(m, GO) is State.CLEAR          # streak broken
    assert drive(m, STOP, 2) is State.CLEAR
    assert drive(m, STOP) is State.STOPPED


def test_a_stop_lasts_trigger_min_s_whatever_the_camera_rate():
    """At 15 Hz one stop frame covers 0.05 s and stops; at 30 Hz it takes two; 0 s stops on the first."""
    m, _, _ = into(State.CLEAR)
    assert drive(m, STOP) is State.STOPPED
    m, _, _ = into(State.CLEAR)
    m.step(GO, *FRESH, stamp_s=10.0)
    m.step(STOP, *FRESH, stamp_s=10.0 + 1 / 30)
    assert m.state is State.CLEAR                # one 30 Hz frame: 33 ms of stop
    m.step(GO, *FRESH, stamp_s=10.0 + 2 / 30)
    m.step(STOP, *FRESH, stamp_s=10.0 + 3 / 30)
    assert m.state is State.CLEAR                # the run was broken: it starts again
    m.step(STOP, *FRESH, stamp_s=10.0 + 4 / 30)
    assert m.state is State.STOPPED              # two frames: 67 ms
    m, _, _ = into(State.CLEAR, trigger_min_s=0.0)
    m.step(GO, *FRESH, stamp_s=10.0)
    m.step(STOP, *FRESH, stamp_s=10.0 + 1 / 30)
    assert m.state is State.STOPPED


def test_a_stop_after_a_gap_in_frames_stops_at_once():
    """The first stop decision after 0.2 s without frames covers the gap: no extra frame is waited for."""
    m, _, _ = into(State.CLEAR)
    m.step(GO, *FRESH, stamp_s=20.0)
    m.step(STOP, *FRESH, stamp_s=20.2)
    assert m.state is State.STOPPED


def test_a_stop_stamped_before_the_last_go_stops_at_once():
    """The clock went back (a bag looped): the run cannot be timed, and a stale stamp never holds a stop."""
    m, _, _ = into(State.CLEAR)
    m.step(GO, *FRESH, stamp_s=500.0)
    m.step(STOP, *FRESH, stamp_s=3.0)
    assert m.state is State.STOPPED


def test_slowing_lasts_trigger_min_s_too():
    m, _, _ = into(State.CLEAR)
    m.step(GO, *FRESH, stamp_s=30.0)
    m.step(SLOW, *FRESH, stamp_s=30.0 + 1 / 30)
    assert m.state is State.CLEAR
    m.step(STOP, *FRESH, stamp_s=30.0 + 2 / 30)    # stop and slow both restrict: the run goes on
    assert m.state is State.CLEAR                  # but the stop's own run is one frame
    m.step(SLOW, *FRESH, stamp_s=30.0 + 3 / 30)
    assert m.state is State.SLOWING


def test_clear_to_slowing_after_trigger_cycles():
    m, _, seen = into(State.CLEAR, trigger_cycles=2)
    assert drive(m, SLOW) is State.CLEAR
    assert drive(m, SLOW) is State.SLOWING
    assert seen[-1].reason.startswith("slow x0.50")


def test_slowing_to_clear_after_release_cycles_and_to_stopped():
    m, _, _ = into(State.SLOWING, release_cycles=3)
    assert drive(m, GO, 2) is State.SLOWING
    assert drive(m, GO) is State.CLEAR
    m, _, _ = into(State.SLOWING)
    assert drive(m, STOP) is State.STOPPED


def test_stopped_to_holding_on_first_cleared_decision():
    m, _, seen = into(State.STOPPED)
    assert drive(m, STOP, 5) is State.STOPPED
    assert drive(m, SLOW) is State.HOLDING
    assert "stop cleared" in seen[-1].reason


def test_holding_needs_both_release_cycles_and_hold_time():
    m, clock, seen = into(State.HOLDING, release_cycles=3, resume_hold_s=1.0)
    assert drive(m, GO, 3) is State.HOLDING     # cycles done, no time has passed
    clock.t += 0.99
    assert drive(m, GO) is State.HOLDING
    clock.t += 0.01
    assert drive(m, GO) is State.CLEAR
    assert seen[-1].source is State.HOLDING and "released after 5 clear cycles and 1.00 s" in seen[-1].reason


def test_holding_time_alone_is_not_enough():
    m, clock, _ = into(State.HOLDING, release_cycles=3, resume_hold_s=1.0)
    clock.t += 10.0
    assert drive(m, GO, 2) is State.HOLDING
    assert drive(m, GO) is State.CLEAR


def test_holding_counts_are_reset_by_a_stop_and_tick_releases_on_time():
    m, clock, _ = into(State.HOLDING, release_cycles=2, resume_hold_s=1.0, trigger_cycles=2)
    drive(m, GO)
    drive(m, STOP)                               # one stop: not confirmed, but the hold count restarts
    assert m.state is State.HOLDING and m.hold_cycles == 0
    drive(m, GO, 2)
    assert m.state is State.HOLDING              # no time yet
    clock.t += 1.0
    assert m.tick(*FRESH) is State.CLEAR         # the watchdog tick releases once the time is up


def test_holding_to_slowing_and_back_to_stopped():
    m, clock, _ = into(State.HOLDING, release_cycles=1, resume_hold_s=0.0)
    assert drive(m, SLOW) is State.SLOWING
    m, _, _ = into(State.HOLDING)
    assert drive(m, STOP) is State.STOPPED


# ---- fault and latch -----------------------------------------------------------------------------------

def test_fault_recovers_into_holding_when_inputs_are_back():
    m, _, seen = into(State.FAULT)
    assert drive(m, GO, ages=(0.9, 0.1)) is State.FAULT
    assert drive(m, GO) is State.HOLDING
    assert "inputs back" in seen[-1].reason


def test_fault_recovers_into_stopped_on_a_stop_decision():
    m, _, _ = into(State.FAULT)
    assert drive(m, STOP) is State.STOPPED


def test_latched_fault_waits_for_reset():
    m, _, seen = into(State.FAULT, latch_faults=True)
    assert m.latched
    assert drive(m, GO, 5) is State.FAULT
    assert m.reset(0.9, 0.1) is False and m.state is State.FAULT   # inputs still stale: refused
    assert m.reset(*FRESH) is True and m.state is State.HOLDING
    assert seen[-1].trigger == "operator_reset" and not m.latched


def test_a_fault_entered_without_latch_does_not_latch_and_keeps_a_latch_it_had():
    m, _, seen = into(State.CLEAR, latch_faults=True)
    assert m.tick(*FRESH, failure="waiting for fresh inputs", latch=False) is State.FAULT and not m.latched
    assert m.last_transition is seen[-1] and m.last_transition.dest is State.FAULT
    assert drive(m, GO) is State.HOLDING  # not latched: it recovers on its own
    m, _, _ = into(State.FAULT, latch_faults=True)
    m.tick(*FRESH, failure="again", latch=False)
    assert m.latched  # the latch it had stays until the operator's reset
    assert m.tick(*FRESH, failure="a real fault") is State.FAULT and m.latched


def test_reset_outside_fault_is_a_no_op():
    m, _, seen = into(State.CLEAR)
    n = len(seen)
    assert m.reset(*FRESH) is False and m.state is State.CLEAR and len(seen) == n


# ---- records and diagram -------------------------------------------------------------------------------

def test_every_transition_is_recorded_with_reason_and_stamp():
    m, clock, seen = machine()
    drive(m, GO)
    clock.t = 105.0
    drive(m, STOP)
    assert [(t.source, t.dest) for t in seen] == [(State.STARTING, State.CLEAR), (State.CLEAR, State.STOPPED)]
    assert all(isinstance(t, Transition) and t.reason for t in seen)
    assert seen[-1].stamp_s == 105.0 and m.state_since_s == 105.0
    assert seen[-1].as_dict()["to"] == "stopped"


def test_a_failing_listener_does_not_break_the_machine():
    def boom(_):
        raise RuntimeError("disk on fire")

    m = SupervisorMachine(SupervisorConfig(), clock=lambda: 0.0, listener=boom)
    assert drive(m, STOP) is State.STOPPED


def test_mermaid_lists_every_table_edge():
    text = mermaid()
    assert text.startswith("stateDiagram-v2\n    [*] --> starting\n")
    n_edges = sum(len(r.sources) for r in SupervisorMachine.TABLE)
    assert text.count(" --> ") == n_edges + 1
    assert "holding --> clear: [hold_done, go_decided]" in text
    assert "fault --> holding: operator_reset [inputs_fresh]" in text
    assert {s.value for s in State} <= set(text.replace(":", " ").split())


def test_slowing_keeps_the_last_slow_scale_while_the_release_debounces():
    m, _, _ = into(State.SLOWING, release_cycles=3)
    drive(m, GO, 2)
    assert m.state is State.SLOWING and m.gate_decision is SLOW
    drive(m, GO)
    assert m.state is State.CLEAR and m.gate_decision is GO


def test_reset_into_stopped_when_the_decision_is_stop():
    m, _, seen = into(State.FAULT, latch_faults=True)
    drive(m, STOP, 2)
    assert m.state is State.FAULT
    assert m.reset(*FRESH) and m.state is State.STOPPED and seen[-1].trigger == "operator_reset"


def test_table_rows_are_all_reachable_edges():
    # every (source, dest, trigger) in the table is distinct and no row leaves a state it cannot be in
    edges = [(s, r.dest, r.trigger, r.guards) for r in SupervisorMachine.TABLE for s in r.sources]
    assert len(edges) == len(set(edges))
    assert all(s is not d for s, d, _, _ in edges)

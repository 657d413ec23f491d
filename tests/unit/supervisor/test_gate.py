"""The gate's properties over all states, decisions and inputs (hypothesis), plus the per-state table."""
import math

import pytest
from hypothesis import given, settings, strategies as st

from policies.base import Action, Decision
from supervisor.gate import ZERO, Command, gate
from supervisor.machine import State

component = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e308, max_value=1e308),
    st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 1e308, -1e308]),
)
commands = st.builds(Command, *(component for _ in range(6)))
scales = st.one_of(st.floats(min_value=0.0, max_value=1.0), st.sampled_from([0.0, 1.0, 5e-324, 1 - 1e-16]))
decisions = st.one_of(
    st.builds(Decision.go, st.text(max_size=5)),
    st.builds(Decision.stop, st.text(max_size=5)),
    st.builds(Decision.slow, st.text(max_size=5), scales),
)
states = st.sampled_from(list(State))


@settings(max_examples=600, deadline=None)
@given(states, decisions, commands)
def test_output_never_exceeds_input_and_never_flips_sign(state, decision, cmd):
    out = gate(state, decision, cmd)
    assert out.is_finite()
    if not cmd.is_finite():
        assert out == ZERO
        return
    for i, o in zip(cmd.as_tuple(), out.as_tuple()):
        assert abs(o) <= abs(i)
        assert o == 0.0 or math.copysign(1.0, o) == math.copysign(1.0, i)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([State.STARTING, State.STOPPED, State.FAULT, State.HOLDING]), decisions, commands)
def test_zero_states_output_exactly_zero(state, decision, cmd):
    out = gate(state, decision, cmd)
    assert out == ZERO and all(math.copysign(1.0, v) == 1.0 for v in out.as_tuple())  # +0.0, not -0.0


@settings(max_examples=300, deadline=None)
@given(decisions, commands)
def test_clear_passes_finite_commands_unchanged(decision, cmd):
    out = gate(State.CLEAR, decision, cmd)
    assert out == (cmd if cmd.is_finite() else ZERO)


@settings(max_examples=300, deadline=None)
@given(scales, commands)
def test_slowing_scales_by_the_decision(scale, cmd):
    out = gate(State.SLOWING, Decision.slow("ttc", scale), cmd)
    if not cmd.is_finite() or scale == 0.0:
        assert out == ZERO
    else:
        assert out.as_tuple() == tuple(v * scale for v in cmd.as_tuple())


@given(st.integers(min_value=0, max_value=5), st.sampled_from([math.nan, math.inf, -math.inf]), states)
def test_one_non_finite_component_zeroes_all(index, bad, state):
    values = [0.5, -0.2, 0.0, 0.0, 0.0, 0.3]
    values[index] = bad
    assert gate(state, Decision.go(), Command(*values)) == ZERO


@pytest.mark.parametrize("state, decision, expected", [
    (State.CLEAR, Decision.go(), (0.4, 0.0, 0.0, 0.0, 0.0, -0.6)),
    (State.SLOWING, Decision.slow("x", 0.5), (0.2, 0.0, 0.0, 0.0, 0.0, -0.3)),
    (State.SLOWING, Decision.stop("x"), ZERO.as_tuple()),
    (State.STOPPED, Decision.go(), ZERO.as_tuple()),
    (State.HOLDING, Decision.go(), ZERO.as_tuple()),
    (State.STARTING, Decision.go(), ZERO.as_tuple()),
    (State.FAULT, Decision.go(), ZERO.as_tuple()),
])
def test_per_state_table(state, decision, expected):
    assert gate(state, decision, Command(0.4, 0, 0, 0, 0, -0.6)).as_tuple() == pytest.approx(expected)


def test_command_round_trip_and_json_form():
    c = Command.from_tuple([1, 2, 3, 4, 5, math.nan])
    assert c.as_tuple()[:5] == (1.0, 2.0, 3.0, 4.0, 5.0) and not c.is_finite()
    assert c.as_dict()["angular_z"] is None
    with pytest.raises(ValueError):
        Command.from_tuple([1, 2])

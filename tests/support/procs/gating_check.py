"""Shared by the durability test and its child processes: a SupervisorService on a simulated clock, fed
fresh inputs, and the check that gating still works (pass when fresh, zero when stale or non-finite)."""
import math
import time

from perception.types import OdomSample, RobotState
from supervisor.build import build_service
from supervisor.config import Config
from supervisor.events.writer import EventWriter
from supervisor.gate import ZERO, Command
from supervisor.core import SupervisorService


class SimClock:
    def __init__(self) -> None:
        self.t = 1.0e9

    def __call__(self) -> float:
        return self.t


def clear_service(db, clock: SimClock) -> SupervisorService:
    svc = build_service(Config(), clock=clock, events=EventWriter(db, clock=clock))
    svc.start()
    return svc


def feed(svc: SupervisorService, clock: SimClock, cycles: int = 1) -> None:
    for _ in range(cycles):
        clock.t += 0.05
        svc.on_odom(OdomSample(clock.t, 0.0, 0.0, 0.0, 0.2, 0.0))
        svc.on_frame([], [], RobotState(0.0, 0.0, 0.0, 0.2, 0.0, clock.t), clock.t)


def gating_still_works(svc: SupervisorService, clock: SimClock, timeout_s: float = 10.0) -> None:
    """Fresh inputs: the command passes; stale: the watchdog faults and the output is zero; fresh again: passes."""
    feed(svc, clock, 5)
    cmd = Command(0.4, 0.0, 0.0, 0.0, 0.0, 0.2)
    assert svc.state.value == "clear", svc.state
    assert svc.on_command(cmd, clock.t) == cmd
    assert svc.on_command(Command(math.nan), clock.t) == ZERO
    clock.t += 2.0  # no frames for 2 s
    assert svc.tick() == ZERO and svc.state.value == "fault"
    assert svc.on_command(cmd, clock.t) == ZERO
    # inputs back: a fault without latch clears after the resume hold (simulated time moves with each frame)
    deadline = time.monotonic() + timeout_s
    while svc.state.value != "clear":
        assert time.monotonic() < deadline, f"still {svc.state.value} with fresh inputs"
        feed(svc, clock)
        svc.tick()
    assert svc.on_command(cmd, clock.t) == cmd

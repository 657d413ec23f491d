"""InputStat and the service's watchdog without ROS: stamps ahead of the clock, and zeros that stop."""
from __future__ import annotations

from supervisor.config import Config, merge
from supervisor.build import build_service
from supervisor.core import SupervisorService
from supervisor.gate import ZERO, Command
from supervisor.input_stat import InputStat


def test_a_stamp_ahead_of_the_clock_is_not_fresh_and_says_by_how_much():
    st = InputStat(max_future_s=0.2)
    assert st.seen(10.0, 10.1) and abs(st.age_s(10.1) - 0.1) < 1e-9
    assert not st.seen(15.1, 10.1)                      # 5 s ahead: counted, not fresh
    assert st.last_s == 10.0 and st.count == 2 and st.age_s(11.0) == 1.0
    assert st.ahead_reason("odometry") == "odometry stamped 5.0 s ahead of this clock (more than 0.2 s)"
    assert st.seen(10.25, 10.1)                         # within the bound: trusted again
    assert st.ahead_reason("odometry") is None and st.last_s == 10.25
    assert st.seen(1000.0, 0.0) and st.ahead_s is None   # a clock not started judges nothing


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _service(tmp_path, clock) -> SupervisorService:
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "e.sqlite")}, "recording": {"enabled": False}})
    service = build_service(cfg, clock=clock)
    service.start()
    return service


def test_zeros_for_stop_pub_timeout_after_the_last_command_then_silence(tmp_path):
    clock = Clock()
    service = _service(tmp_path, clock)
    try:
        sup = service.config().supervisor
        service.on_command(Command.from_tuple((0.3, 0, 0, 0, 0, 0.1)), clock())
        t_last = clock()
        outs = []
        while clock.t < t_last + sup.stop_pub_timeout_s + 1.0:
            clock.t += 0.05
            outs.append((round(clock.t - t_last, 2), service.tick()))
        zeros = [t for t, out in outs if out == ZERO]
        assert zeros and max(zeros) <= sup.stop_pub_timeout_s + 1e-9          # then nothing
        assert all(out is None for t, out in outs if t > sup.stop_pub_timeout_s)
        # the next command starts it again
        service.on_command(Command.from_tuple((0.3, 0, 0, 0, 0, 0.1)), clock())
        clock.t += sup.cmd_timeout_s + 0.1
        assert service.tick() == ZERO
    finally:
        service.close()


def test_an_odometry_stream_stamped_ahead_faults_and_says_so(tmp_path):
    clock = Clock()
    service = _service(tmp_path, clock)
    try:
        from perception.types import OdomSample
        service.on_odom(OdomSample(clock() + 5.0, 0, 0, 0, 0, 0))
        service.tick()
        assert service.status().inputs["odom"].ahead_s == 5.0
        assert service.status().inputs["odom"].age_s is None
        assert "odometry stamped 5.0 s ahead of this clock" in service.status().last_reason
        assert service.state.value == "fault"
    finally:
        service.close()

"""Simulated time: the supervisor (``deepspatial run --only supervisor``, its own process) under
``use_sim_time`` follows the ``/clock`` this test publishes at 0.5x and at 2x real time. It leaves ``starting``,
gates commands, and faults when odometry stops, its timeouts measured in simulated seconds: the state's
``since_s`` is on the simulated timeline (it starts at 1000 s, far from the epoch), the fault comes
``odom_timeout_s`` of *simulated* time after the last odometry stamp, which is twice that in wall time at
0.5x. A jump back of the clock (a bag restarting) faults until inputs are fresh on the new timeline.
"""
from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(150)]
rclpy = pytest.importorskip("rclpy")

from testbed.fake_robot import VX, FakeRobot  # noqa: E402
from testbed.ros_harness import RosProcess, new_domain_id, ros_env, stale_age_s, wait_until  # noqa: E402

SLACK_SIM_S = 1.0   # scheduling allowance on a shared 2-core machine, in simulated seconds


#: odometry's timeout in simulated seconds: 0.5 s at 2x is a quarter second of wall time, a gap a busy machine's
#: scheduling once opened in the stream before the test stopped it
ODOM_TIMEOUT_S = 1.0


def _supervisor(tmp_path: Path, domain: int, perception_timeout_s: float = 0.5) -> RosProcess:
    cfg = tmp_path / "config.yaml"
    # under simulated time the node clock lags the publishers' by /clock's period and delivery (x the rate):
    # the README says to allow for it in ros.max_future_stamp_s, as this does for a loaded 2-core machine
    cfg.write_text(yaml.safe_dump({"events": {"path": str(tmp_path / "events.sqlite")}, "api": {"enabled": False},
                                   "ros": {"max_future_stamp_s": 1.0},
                                   "supervisor": {"perception_timeout_s": perception_timeout_s,
                                                  "odom_timeout_s": ODOM_TIMEOUT_S}}))
    return RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor", "--no-api", "--config", str(cfg),
                       "--ros-args", "-p", "use_sim_time:=true"], ros_env(domain), "supervisor")


@pytest.mark.parametrize("rate", [0.5, 2.0])
def test_supervisor_runs_on_simulated_time(tmp_path, rate):
    timeout_s = ODOM_TIMEOUT_S
    domain = new_domain_id()
    robot = FakeRobot(domain, sim_rate=rate)
    # perception's timeout long, so only the input this stops (odometry) can fault it: at 2x, 0.5 s is 0.25 s of
    # wall time, which a busy machine's scheduling once opened between two tracks messages
    sup = _supervisor(tmp_path, domain, perception_timeout_s=2.0)
    try:
        _, clear = robot.state("clear", timeout_s=40.0)
        assert 1000.0 <= clear["since_s"] <= robot.now(), clear   # on the simulated timeline, not the epoch
        t = time.monotonic()
        wait_until(lambda: robot.outputs_since(t).count(VX) >= 10, 10.0, what="commands passed in clear")

        # the fault this causes, not one before it: beside CPU hogs the stand-in (in this process) once went
        # 0.8 s without publishing while commands were passing, and the supervisor rightly faulted then
        j = len(robot.states)
        robot.odom_on = False
        wall_stop = time.monotonic()
        i, fault = robot.state("fault", start=j, timeout_s=15.0)
        wall_s = time.monotonic() - wall_stop
        waited_sim_s = fault["since_s"] - robot.last_odom_s
        age_s = stale_age_s(fault["reason"], "odometry")   # from the newest sample it took (best effort)
        assert timeout_s <= age_s <= timeout_s + SLACK_SIM_S, (age_s, fault)
        assert waited_sim_s <= timeout_s + SLACK_SIM_S, (waited_sim_s, fault)
        assert -0.005 <= age_s - waited_sim_s <= 0.25, (age_s, waited_sim_s)   # a few lost, not the stream
        if rate < 1.0:   # on the wall clock it would have faulted after 0.5 s
            assert wall_s >= 0.9 * (timeout_s / rate) - 0.02 * 2, wall_s
        t = time.monotonic()
        wait_until(lambda: len(robot.outputs_since(t)) >= 5, 10.0, what="outputs in fault")
        assert set(robot.outputs_since(t)) == {0.0}

        robot.odom_on = True   # fresh again: back through holding to clear
        robot.state("clear", start=i, timeout_s=20.0)
    finally:
        robot.close()
        assert sup.stop() == 0, sup.output()


def test_clock_jumping_back_faults_until_inputs_are_fresh(tmp_path):
    domain = new_domain_id()
    robot = FakeRobot(domain, sim_rate=1.0)
    sup = _supervisor(tmp_path, domain)
    try:
        i, _ = robot.state("clear", timeout_s=40.0)
        robot.clock._start_s -= 30.0          # a bag restarting 30 s earlier: every stamp follows the clock
        j, fault = robot.state("fault", start=i, timeout_s=10.0)
        # the jump callback, or a message of the old timeline judged on the new clock first (30 s ahead of it):
        # whichever the executor runs first names the fault; both are the jump
        assert "clock went back" in fault["reason"] or "s ahead of this clock" in fault["reason"], fault
        _, clear = robot.state("clear", start=j, timeout_s=20.0)   # inputs on the new timeline are not dropped
        assert clear["since_s"] < fault["since_s"] + 5.0
    finally:
        robot.close()
        assert sup.stop() == 0, sup.output()

"""The managed mode (``deepspatial run --only supervisor --managed``) driven from another process through
``lifecycle_msgs/srv/ChangeState`` and ``GetState``, as ``nav2_lifecycle_manager`` does: configure, activate,
deactivate, activate, deactivate + cleanup (a manager's reset), shutdown. ``cmd_vel`` is checked in each state
(unconfigured and inactive: at most one zero, then nothing, with commands coming; active: commands pass), and
the event log afterwards (every transition on record, in order, no collision episode left open).
"""
from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402

from supervisor.ros.supervisor_node import NODE_NAME  # noqa: E402
from testbed.fake_robot import VX, FakeRobot  # noqa: E402
from testbed.ros_harness import RosProcess, call_service, change_state, new_domain_id, ros_env, wait_until  # noqa: E402

QUIET_S = 1.5   # how long "then nothing" is watched (30 commands at 20 Hz)


class Manager:
    """What nav2_lifecycle_manager calls, from the test's own node."""

    def __init__(self, node, name: str = NODE_NAME) -> None:
        self._change = node.create_client(ChangeState, f"/{name}/change_state")
        self._get = node.create_client(GetState, f"/{name}/get_state")
        for c in (self._change, self._get):
            wait_until(c.service_is_ready, 30.0, interval_s=0.05, what=f"{c.srv_name} ready")

    def change(self, transition: int) -> bool:
        return change_state(self._change, self._get, transition)

    def state(self) -> str:
        return call_service(self._get, GetState.Request()).current_state.label


def _settled(outs: list, quiet_s: float = 0.3, timeout_s: float = 5.0) -> int:
    """How many outputs there are once none has come for ``quiet_s`` (at most ``timeout_s``)."""
    state = {"n": len(outs), "since": time.monotonic()}

    def still() -> bool:
        if len(outs) != state["n"]:
            state["n"], state["since"] = len(outs), time.monotonic()
        return time.monotonic() - state["since"] >= quiet_s

    wait_until(still, timeout_s, interval_s=0.02, what="outputs settled")
    return state["n"]


def _quiet(robot: FakeRobot, since: float) -> list[float]:
    """Outputs from ``since`` to ``QUIET_S`` later (commands keep coming)."""
    time.sleep(QUIET_S)   # a window watched on purpose: nothing may come in it
    return robot.outputs_since(since)


def test_nav2_style_lifecycle(tmp_path: Path):
    db = tmp_path / "events.sqlite"
    cfg = tmp_path / "config.yaml"
    cfg.write_text(yaml.safe_dump({"events": {"path": str(db)}, "api": {"enabled": False}}))
    domain = new_domain_id()
    robot = FakeRobot(domain)
    sup = RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor", "--no-api", "--managed",
                      "--config", str(cfg)], ros_env(domain), "supervisor")
    try:
        sup.wait_for_line(lambda s: "ready" in s, 60.0)
        mgr = Manager(robot.node)
        assert mgr.state() == "unconfigured"
        assert set(_quiet(robot, time.monotonic())) <= {0.0}          # commands flow, nothing passes

        t = time.monotonic()
        assert mgr.change(Transition.TRANSITION_CONFIGURE) and mgr.state() == "inactive"
        outs = _quiet(robot, t)
        assert outs in ([], [0.0]), outs                               # one zero, then nothing

        for _ in range(2):                                            # activate, deactivate, twice
            n = len(robot.states)
            t = time.monotonic()
            assert mgr.change(Transition.TRANSITION_ACTIVATE) and mgr.state() == "active"
            robot.state("clear", start=n, timeout_s=20.0)
            wait_until(lambda: robot.outputs_since(t).count(VX) >= 10, 10.0, what="commands passing while active")
            t = time.monotonic()
            assert mgr.change(Transition.TRANSITION_DEACTIVATE) and mgr.state() == "inactive"
            t_off = time.monotonic()
            outs = _quiet(robot, t)
            after = robot.outputs_since(t_off + 0.2)                  # answers already in flight may land first
            assert outs and outs[-1] == 0.0 and set(after) <= {0.0} and len(after) <= 1, outs

        t = time.monotonic()
        assert mgr.change(Transition.TRANSITION_CLEANUP) and mgr.state() == "unconfigured"
        assert _quiet(robot, t) in ([], [0.0])
        assert mgr.change(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert sup.proc.wait(15) == 0, sup.output()                  # finalized: the process ends by itself
    finally:
        robot.close()
        sup.stop()
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        lifecycle = [r[0] for r in conn.execute("SELECT reason FROM events WHERE kind = 'lifecycle' ORDER BY id")]
        still_open = conn.execute("SELECT COUNT(*) FROM events WHERE open = 1").fetchone()[0]
    finally:
        conn.close()
    assert lifecycle == ["configured (inactive)", "activated", "deactivated", "activated", "deactivated",
                         "cleaned up (unconfigured)", "shut down from unconfigured"], lifecycle
    assert still_open == 0


def test_a_transition_the_log_cannot_commit_goes_through_errorprocessing_to_zero(tmp_path: Path):
    """In one process (the error must be real, not injected): the event log dies (closed under the node) while
    active; deactivate cannot put itself on record, so it is an error: ErrorProcessing publishes zero and the
    node is unconfigured, answering nothing."""
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.signals import SignalHandlerOptions

    from supervisor.build import build_service
    from supervisor.config import Config, merge
    from supervisor.ros import ros_io
    from supervisor.ros.supervisor_node import ManagedSupervisorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id(), signal_handler_options=SignalHandlerOptions.NO)
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "events.sqlite")}, "api": {"enabled": False}})
    service = build_service(cfg)
    service.start()
    node = ManagedSupervisorNode(cfg, service, context=ctx)
    io = rclpy.create_node("lifecycle_probe", context=ctx)
    outs: list[float] = []
    io.create_subscription(Twist, "/cmd_vel", lambda m: outs.append(m.linear.x), ros_io.COMMAND_QOS)
    cmd = io.create_publisher(Twist, "/cmd_vel_smoothed", ros_io.COMMAND_QOS)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(io)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()

    def label() -> str:
        return node._state_machine.current_state[1]   # what GetState answers
    try:
        wait_until(lambda: cmd.get_subscription_count() and node.count_subscribers("/cmd_vel"), 10.0,
                   what="probe matched")
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS and label() == "inactive"
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS and label() == "active"
        n = len(outs)
        cmd.publish(Twist())
        wait_until(lambda: len(outs) > n, 5.0, what="an answer while active (zero: no inputs yet)")
        service.events.close()                                     # the log is gone
        n = len(outs)
        assert node.trigger_deactivate() == TransitionCallbackReturn.ERROR
        assert label() == "unconfigured"
        # two zeros: deactivate's own, then ErrorProcessing's (the second may still be in flight when the
        # first arrives on a busy machine: wait for both before watching for silence)
        wait_until(lambda: len(outs) >= n + 2, 5.0, what="a zero from deactivate and one from ErrorProcessing")
        assert set(outs[n:]) == {0.0}
        # a watchdog zero published while still active may still be in flight on a busy machine: the count is
        # taken once nothing has come for a while (bounded), then commands are sent and nothing may answer them
        m = _settled(outs)
        assert set(outs) == {0.0}
        for _ in range(10):
            cmd.publish(Twist())
        time.sleep(QUIET_S)   # a window watched on purpose: nothing may come in it
        assert not node.gating and len(outs) == m                 # unconfigured: nothing answered
    finally:
        ex.shutdown()
        spinner.join(5.0)
        node.destroy_node()
        io.destroy_node()
        rclpy.try_shutdown(context=ctx)
        service.close()

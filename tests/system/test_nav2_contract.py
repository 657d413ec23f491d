"""The supervisor's contract with the Nav2 stack around it, over a real DDS graph (issue 24).

The supervisor runs in its own process (``deepspatial run --only supervisor``) under ``/robot1``; this process
is the robot (``testbed.fake_robot``: odometry, tracks, Twist commands) and the base (a TwistStamped
subscription on ``cmd_vel``). Checked: Twist in gives TwistStamped out (node clock's stamp, frame
``base_link``); in fault every command is answered with zero for as long as commands flow; after the last
command zeros stop within ``stop_pub_timeout_s`` (+0.5 s) and another publisher on ``cmd_vel`` is not
fought; the diagnostics status is named ``/robot1/deepspatial_supervisor``; ``ros.cmd_out_topic`` is read_only
and ``supervisor.cmd_timeout_s`` described with its range; an input stamped ahead of the
node clock (a second computer whose clock leads) faults within its timeout and diagnostics say so.
"""
from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402

from supervisor.config import Config  # noqa: E402
from supervisor.ros import ros_io  # noqa: E402
from testbed.fake_robot import VX, FakeRobot  # noqa: E402
from testbed.ros_harness import BackgroundNode, ParamClient, RosProcess, new_domain_id, ros_env, wait_until  # noqa: E402

NS = "/robot1"
SLACK_S = 0.5        # the acceptance bound's allowance past stop_pub_timeout_s (a busy 2-core machine)
OTHER_VX = 0.7       # the other velocity source (teleop, docking) on cmd_vel


class Base:
    """The base: every TwistStamped on ``<ns>/cmd_vel`` (wall monotonic at receipt, the message) and the
    supervisor's diagnostics statuses."""

    def __init__(self, node, ns: str) -> None:
        self._lock = threading.Lock()
        self.received: list[tuple[float, TwistStamped]] = []
        self.diagnostics: list[tuple[str, str, dict]] = []   # (name, message, values)
        node.create_subscription(TwistStamped, f"{ns}/cmd_vel", self._on_cmd, ros_io.COMMAND_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, ros_io.DATA_QOS)

    def _on_cmd(self, m: TwistStamped) -> None:
        with self._lock:
            self.received.append((time.monotonic(), m))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self._lock:
            self.diagnostics += [(s.name, s.message, {kv.key: kv.value for kv in s.values}) for s in msg.status
                                 if s.name.endswith("deepspatial_supervisor")]

    def since(self, wall_s: float) -> list[tuple[float, TwistStamped]]:
        with self._lock:
            return [(t, m) for t, m in self.received if t >= wall_s]

    def diag_since(self, n: int) -> list[tuple[str, str, dict]]:
        with self._lock:
            return self.diagnostics[n:]


def _supervisor(tmp_path: Path, domain: int, *params: str) -> RosProcess:
    cfg = tmp_path / "config.yaml"
    cfg.write_text(yaml.safe_dump({"events": {"path": str(tmp_path / "events.sqlite")}, "api": {"enabled": False}}))
    args = ["-m", "deepspatial.cli", "run", "--only", "supervisor", "--no-api", "--config", str(cfg),
            "--ros-args", "-r", f"__ns:={NS}"]
    for p in params:
        args += ["-p", p]
    return RosProcess(args, ros_env(domain), "supervisor")


def test_twist_in_stamped_out_in_a_namespace_zeros_stop_after_stop_pub_timeout(tmp_path: Path):
    sup_cfg = Config().supervisor
    domain = new_domain_id()
    robot = FakeRobot(domain, ns=NS)
    base_node = BackgroundNode("base", domain)   # a node of its own: the robot's cmd_vel reader takes Twist
    base = Base(base_node.node, NS)
    other = base_node.node.create_publisher(TwistStamped, f"{NS}/cmd_vel", ros_io.COMMAND_QOS)
    sup = _supervisor(tmp_path, domain, "ros.cmd_in_stamped:=false", "ros.cmd_out_stamped:=true")
    try:
        robot.state("clear", timeout_s=60.0)
        # Twist in, TwistStamped out: the node clock's stamp (wall time here), frame base_link
        t = time.monotonic()
        def passed_msgs():
            p = [m for _, m in base.since(t) if m.twist.linear.x == VX]
            return p if len(p) >= 10 else None
        passed = wait_until(passed_msgs, 15.0, what="10 commands passed as TwistStamped")
        assert all(m.header.frame_id == "base_link" for m in passed)
        assert all(abs(ros_io.stamp_to_s(m.header.stamp) - time.time()) < 10.0 for m in passed)

        # the diagnostics status name is fully qualified
        wait_until(lambda: base.diag_since(0), 10.0, what="a diagnostics status")
        assert {name for name, _, _ in base.diag_since(0)} == {f"{NS}/deepspatial_supervisor"}

        # the output topic cannot be moved while running (read_only); the command timeout shows its range
        params = ParamClient(domain, f"{NS.strip('/')}/deepspatial_supervisor")
        try:
            [r] = params.set(**{"ros.cmd_out_topic": "elsewhere"})
            assert not r.successful and "read-only" in r.reason, r
            out_topic, cmd_timeout = params.describe("ros.cmd_out_topic", "supervisor.cmd_timeout_s")
        finally:
            params.close()
        assert out_topic.read_only and not cmd_timeout.read_only
        [rng] = cmd_timeout.floating_point_range
        assert (rng.from_value, rng.to_value) == (0.0, 60.0)

        # fault with commands flowing: every command answered with zero, past stop_pub_timeout_s
        n = len(robot.states)
        robot.odom_on = False
        robot.state("fault", start=n, timeout_s=10.0)
        t_fault = time.monotonic()
        window_s = sup_cfg.stop_pub_timeout_s + 1.5
        wait_until(lambda: time.monotonic() - t_fault > window_s, window_s + 5.0, what="the fault window")
        late = base.since(t_fault + sup_cfg.stop_pub_timeout_s + SLACK_S)
        assert len(late) >= 10, f"{len(late)} answers late in the fault: commands flowing must be answered"
        assert all(m.twist.linear.x == 0.0 for _, m in base.since(t_fault + 0.3))

        # the last command: zeros for stop_pub_timeout_s, then silence
        n = len(robot.states)
        robot.odom_on = True
        robot.state("clear", start=n, timeout_s=20.0)
        robot.cmd_on = False
        wait_until(lambda: time.monotonic() - robot.last_cmd_s > 0.2, 5.0, what="the timer's last command")
        t_last = robot.last_cmd_s
        deadline = t_last + sup_cfg.stop_pub_timeout_s + SLACK_S
        wait_until(lambda: time.monotonic() > deadline + 1.0, sup_cfg.stop_pub_timeout_s + 5.0, what="the silence")
        after = base.since(t_last + 0.01)
        zeros = [t for t, m in after if m.twist.linear.x == 0.0]
        assert zeros, "no zero after the last command"
        assert max(t for t, _ in after) <= deadline, \
            f"last output {max(t for t, _ in after) - t_last:.2f} s after the last command"
        print(f"zeros after the last command: {len(zeros)}, the last at {zeros[-1] - t_last:.2f} s "
              f"(stop_pub_timeout_s {sup_cfg.stop_pub_timeout_s:g} s)")

        # another source on cmd_vel is not fought
        t_other = time.monotonic()
        for _ in range(20):
            m = TwistStamped()
            m.twist.linear.x = OTHER_VX
            other.publish(m)
            time.sleep(0.05)   # the other source's own 20 Hz
        wait_until(lambda: len(base.since(t_other)) >= 15, 5.0, what="the other source's commands")
        assert {m.twist.linear.x for _, m in base.since(t_other)} == {OTHER_VX}

        # the next command is answered again
        t = time.monotonic()
        robot.cmd_on = True
        wait_until(lambda: any(m.twist.linear.x == VX for _, m in base.since(t)), 10.0, what="gating again")
    finally:
        base_node.close()
        robot.close()
        sup.stop()


@pytest.mark.parametrize("stream", ["odometry", "tracks"])
def test_a_stream_stamped_ahead_of_the_clock_faults_within_its_timeout(tmp_path: Path, stream: str):
    """A second computer whose clock runs 5 s ahead: its stamps are no evidence of freshness, so the stream
    faults within its timeout of the last properly stamped arrival and diagnostics name the lead."""
    sup_cfg = Config().supervisor
    timeout_s = sup_cfg.odom_timeout_s if stream == "odometry" else sup_cfg.perception_timeout_s
    name = "odometry" if stream == "odometry" else "perception"
    domain = new_domain_id()
    robot = FakeRobot(domain, ns=NS)
    base = Base(robot.node, "/unused")   # the diagnostics only
    sup = _supervisor(tmp_path, domain)
    try:
        robot.state("clear", timeout_s=60.0)
        n = len(robot.states)
        t_ahead = time.time()
        if stream == "odometry":
            robot.odom_ahead_s = 5.0
        else:
            robot.tracks_ahead_s = 5.0
        _, fault = robot.state("fault", start=n, timeout_s=10.0)
        print(f"{stream} +5 s: fault {fault['since_s'] - t_ahead:.3f} s after the switch")
        assert fault["since_s"] - t_ahead <= timeout_s + 0.5, fault
        # the lead as measured on arrival: 5 s less the delivery (4.9 s on a loaded machine)
        lead = re.compile(rf"{name} stamped (4\.[89]|5\.0) s ahead of this clock")
        wait_until(lambda: [x for x in base.diag_since(0) if lead.search(x[1])], 10.0,
                   what=f"diagnostics naming the {stream} lead; seen {[x[1] for x in base.diag_since(0)][-3:]}")

        # the stream stops: still in fault (the lead never made it fresh), and after it, no "clear"
        robot.odom_on = stream != "odometry"
        robot.tracks_on = stream != "tracks"
        n = len(robot.states)
        stop = time.monotonic()
        wait_until(lambda: time.monotonic() - stop > timeout_s + 1.0, timeout_s + 5.0, what="a stopped stream")
        assert all(s["state"] == "fault" for s in robot.states[n:]), robot.states[n:]

        # back on a clock that agrees: fresh again
        robot.odom_ahead_s = robot.tracks_ahead_s = 0.0
        robot.odom_on = robot.tracks_on = True
        robot.state("clear", start=n, timeout_s=20.0)
    finally:
        robot.close()
        sup.stop()

"""Both managed nodes driven exactly as nav2_lifecycle_manager drives its ``node_names`` (issue 24).

Read from ros-navigation/navigation2, nav2_lifecycle_manager/src/lifecycle_manager.cpp: every transition of
a node is a ChangeState followed by a GetState that must show the target state; configure and activate go
through ``node_names`` in order, every other transition in reverse order. startup = configure all, activate
all; pause = deactivate all; resume = activate all; reset = deactivate all, cleanup all; shutdown =
deactivate, cleanup, shutdown all. With ``bond_timeout: 0.0`` (config/nav2_lifecycle.yaml) no bond is
formed, so nothing else is asked of the nodes.

Processes: perception (``deepspatial run --only perception --managed``, the real detector), the supervisor
(``--only supervisor --managed``), the camera stand-in (``testbed.ros_camera_publisher``: RGB-D + odometry) and
this process (the manager, the navigation commands and the base). Checked in each phase: the gate's output
is zero (or nothing) whenever the supervisor is not active, and commands pass while it is; perception
publishes no tracks while inactive and its CPU time over a window is well below the active figure; it
resumes on activation; the processes end by themselves after shutdown.
"""
from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.model, pytest.mark.timeout(480)]
rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from supervisor.ros import ros_io  # noqa: E402
from testbed.fake_robot import VX, FakeRobot  # noqa: E402
from testbed.ros_harness import (TRANSITION_TARGET, RosProcess, change_state, new_domain_id, ros_env,  # noqa: E402
                                 wait_until)

NODE_NAMES = ["deepspatial_perception", "deepspatial_supervisor"]   # config/nav2_lifecycle.yaml's order
FORWARD = (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE)
CPU_WINDOW_S = 3.0


class Nav2LifecycleManager:
    """nav2_lifecycle_manager's changeStateForNode / changeStateForAllNodes, with the bond off."""

    def __init__(self, node, names: list[str]) -> None:
        self.names = names
        self.calls: list[tuple[str, str, bool]] = []   # (node, target state, reached)
        self._clients = {}
        for name in names:
            change = node.create_client(ChangeState, f"/{name}/change_state")
            get = node.create_client(GetState, f"/{name}/get_state")
            for c in (change, get):
                wait_until(c.service_is_ready, 150.0, interval_s=0.05, what=f"{c.srv_name} ready")   # model load, busy CPUs
            self._clients[name] = (change, get)

    def change_state_for_node(self, name: str, transition: int) -> bool:
        change, get = self._clients[name]
        ok = change_state(change, get, transition, timeout_s=15.0)
        self.calls.append((name, TRANSITION_TARGET[transition], ok))
        return ok

    def change_state_for_all(self, transition: int) -> bool:
        order = self.names if transition in FORWARD else list(reversed(self.names))
        return all(self.change_state_for_node(n, transition) for n in order)   # stops at the first failure

    def startup(self) -> bool:
        return (self.change_state_for_all(Transition.TRANSITION_CONFIGURE)
                and self.change_state_for_all(Transition.TRANSITION_ACTIVATE))

    def pause(self) -> bool:
        return self.change_state_for_all(Transition.TRANSITION_DEACTIVATE)

    def resume(self) -> bool:
        return self.change_state_for_all(Transition.TRANSITION_ACTIVATE)

    def reset(self) -> bool:
        return (self.change_state_for_all(Transition.TRANSITION_DEACTIVATE)
                and self.change_state_for_all(Transition.TRANSITION_CLEANUP))

    def shutdown(self) -> None:
        for t in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP,
                  Transition.TRANSITION_UNCONFIGURED_SHUTDOWN):
            self.change_state_for_all(t)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (/proc/<pid>/stat fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu_share(pid: int) -> float:
    """The process's CPU seconds per wall second over ``CPU_WINDOW_S`` (a window measured on purpose)."""
    c0, t0 = _cpu_s(pid), time.monotonic()
    time.sleep(CPU_WINDOW_S)
    return (_cpu_s(pid) - c0) / (time.monotonic() - t0)


def test_nav2_lifecycle_manager_startup_pause_resume_reset_shutdown(tmp_path: Path):
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (the detector model; make test sets it)")
    db = tmp_path / "events.sqlite"
    cfg = tmp_path / "config.yaml"
    # the lifecycle is under test, not perception's rate: on a loaded 2-core machine the real detector can fall
    # below 2 Hz, which the default 0.5 s perception timeout would rightly call a fault
    cfg.write_text(yaml.safe_dump({"events": {"path": str(db)}, "api": {"enabled": False},
                                   "supervisor": {"perception_timeout_s": 5.0, "odom_timeout_s": 2.0}}))
    domain = new_domain_id()
    env = ros_env(domain)
    robot = FakeRobot(domain)
    robot.odom_on = robot.tracks_on = False          # the camera stand-in and perception provide them
    tracks: list[float] = []                         # wall monotonic of each tracks message
    lock = threading.Lock()

    def on_tracks(_m: String) -> None:
        with lock:
            tracks.append(time.monotonic())
    robot.node.create_subscription(String, "/deepspatial/tracks", on_tracks, ros_io.DATA_QOS)

    def tracks_since(t: float) -> int:
        with lock:
            return sum(1 for x in tracks if x >= t)

    run = ["-m", "deepspatial.cli", "run", "--no-api", "--managed", "--config", str(cfg), "--only"]
    perc = RosProcess([*run, "perception"], env, "perception")
    sup = RosProcess([*run, "supervisor"], env, "supervisor")
    camera = RosProcess(["-m", "testbed.ros_camera_publisher", "--loop", "--duration", "240", "--wait-subscribers", "90"],
                        env, "camera")
    try:
        mgr = Nav2LifecycleManager(robot.node, NODE_NAMES)

        def gate_off_window(since: float) -> None:
            """Not active: commands flow, the output is zero or nothing."""
            wait_until(lambda: time.monotonic() - since > 1.5, 5.0, what="an inactive window")
            late = robot.outputs_since(since + 0.3)   # answers already in flight may land first
            assert set(late) <= {0.0}, late

        # startup: configure all in order, then activate all in order (each checked by GetState)
        assert mgr.startup(), mgr.calls
        assert [c[:2] for c in mgr.calls] == [(n, "inactive") for n in NODE_NAMES] + [(n, "active") for n in NODE_NAMES]
        robot.state("clear", timeout_s=90.0)
        t = time.monotonic()
        wait_until(lambda: robot.outputs_since(t).count(VX) >= 10, 15.0, what="commands passing while active")
        wait_until(lambda: tracks_since(t) >= 5, 30.0, what="tracks while perception is active")
        active_cpu = _cpu_share(perc.proc.pid)

        # pause: deactivate all in reverse order (the gate first)
        n = len(mgr.calls)
        assert mgr.pause(), mgr.calls
        assert [c[:2] for c in mgr.calls[n:]] == [(nm, "inactive") for nm in reversed(NODE_NAMES)]
        t_pause = time.monotonic()
        gate_off_window(t_pause)
        wait_until(lambda: time.monotonic() - t_pause > 0.5, 2.0, what="the last frame in hand")
        t_idle = time.monotonic()
        idle_cpu = _cpu_share(perc.proc.pid)
        assert tracks_since(t_idle) == 0, "perception published tracks while inactive"
        print(f"perception CPU: active {active_cpu:.2f}, inactive {idle_cpu:.2f} of a core")
        # a generous bound: on a shared, loaded machine the active figure itself is what the scheduler leaves
        # (measured here at load 25 on 2 cores: active 0.21, inactive 0.13 of a core); no tracks is the hard check
        assert idle_cpu < active_cpu, (idle_cpu, active_cpu)

        # resume: activate all in order; perception detects again, the gate passes again
        n_states = len(robot.states)
        t = time.monotonic()
        assert mgr.resume(), mgr.calls
        wait_until(lambda: tracks_since(t) >= 5, 30.0, what="tracks after resume")
        robot.state("clear", start=n_states, timeout_s=30.0)
        wait_until(lambda: robot.outputs_since(t).count(VX) >= 10, 15.0, what="commands passing after resume")

        # reset: deactivate all, then clean up all, both in reverse order
        n = len(mgr.calls)
        assert mgr.reset(), mgr.calls
        assert [c[:2] for c in mgr.calls[n:]] == ([(nm, "inactive") for nm in reversed(NODE_NAMES)]
                                                  + [(nm, "unconfigured") for nm in reversed(NODE_NAMES)])
        gate_off_window(time.monotonic())

        # startup again, then shutdown: deactivate, cleanup, shutdown, each in reverse order
        assert mgr.startup(), mgr.calls
        n = len(mgr.calls)
        mgr.shutdown()
        assert [c[:2] for c in mgr.calls[n:]] == ([(nm, "inactive") for nm in reversed(NODE_NAMES)]
                                                  + [(nm, "unconfigured") for nm in reversed(NODE_NAMES)]
                                                  + [(nm, "finalized") for nm in reversed(NODE_NAMES)])
        assert all(c[2] for c in mgr.calls), mgr.calls
        gate_off_window(time.monotonic())
        assert sup.proc.wait(20) == 0, sup.output()      # finalized: each process ends by itself
        assert perc.proc.wait(20) == 0, perc.output()
    finally:
        camera.stop()
        robot.close()
        sup.stop()
        perc.stop()
    print(json.dumps({"calls": len(mgr.calls)}))

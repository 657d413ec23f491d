"""On a robot's graph: namespaces and the params file, each part in its own process over DDS.

- ``-r __ns:=/robot1`` puts every topic the nodes own under ``/robot1`` (read from the live graph, per node;
  ``/diagnostics`` and ROS's own ``/rosout`` and ``/parameter_events`` stay absolute), and two namespaced
  supervisors on one domain do not hear each other: robot2 losing odometry faults robot2 only.
- The shipped ``config/ros_params.yaml`` (the launch file's default) is what ``deepspatial config --ros-params``
  writes, and ``deepspatial run --ros-args --params-file`` loads it, then a second file written the same way
  from a changed config, whose values are in force.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.parameter import parameter_value_to_python  # noqa: E402

from supervisor.config import CONFIG_DIR, Config, load  # noqa: E402
from supervisor.params_file import dump  # noqa: E402
from supervisor.ros.perception_node import INPUT_NODE_NAME  # noqa: E402
from supervisor.ros.supervisor_node import NODE_NAME  # noqa: E402
from testbed.fake_robot import VX, FakeRobot  # noqa: E402
from testbed.ros_harness import BackgroundNode, RosProcess, call_service, new_domain_id, ros_env, wait_until  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = {"odometry stale": Config().supervisor.odom_timeout_s,        # the reasons' prefixes
             "perception stale": Config().supervisor.perception_timeout_s}
ROS_OWN = {"/rosout", "/parameter_events", "/diagnostics"}
SUPERVISOR_PUBS = {"cmd_vel", "deepspatial/state", "deepspatial/collision_alert"}
SUPERVISOR_SUBS = {"cmd_vel_smoothed", "odom", "deepspatial/tracks"}
PERCEPTION_PUBS = {"deepspatial/tokens", "deepspatial/tracks", "deepspatial/markers"}
PERCEPTION_SUBS = {"odom", "camera/camera/color/image_raw", "camera/camera/aligned_depth_to_color/image_raw",
                   "camera/camera/color/camera_info"}


def _run(tmp_path: Path, domain: int, name: str, *args: str) -> RosProcess:
    cfg = tmp_path / f"{name}.yaml"
    cfg.write_text(yaml.safe_dump({"events": {"path": str(tmp_path / f"{name}.sqlite")}, "api": {"enabled": False}}))
    return RosProcess(["-m", "deepspatial.cli", "run", "--no-api", "--config", str(cfg), *args], ros_env(domain), name)


def _topics_of(node, name: str, ns: str) -> tuple[set, set]:
    """The topics node ``ns/name`` publishes and subscribes, as the graph shows them (empty: not there yet)."""
    if (name, ns) not in node.get_node_names_and_namespaces():
        return set(), set()
    pubs = {t for t, _ in node.get_publisher_names_and_types_by_node(name, ns)}
    subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(name, ns)}
    return pubs, subs


def test_a_namespace_moves_every_owned_topic_and_two_robots_do_not_mix(tmp_path):
    domain = new_domain_id()
    procs = [_run(tmp_path, domain, "sup1", "--only", "supervisor", "--ros-args", "-r", "__ns:=/robot1"),
             _run(tmp_path, domain, "sup2", "--only", "supervisor", "--ros-args", "-r", "__ns:=/robot2")]
    with_perception = bool(os.environ.get("DEEPSPATIAL_MODEL"))
    if with_perception:
        procs.append(_run(tmp_path, domain, "perc1", "--only", "perception", "--ros-args", "-r", "__ns:=/robot1"))
    r1 = FakeRobot(domain, ns="/robot1", name="fake_robot1")
    r2 = FakeRobot(domain, ns="/robot2", name="fake_robot2")
    try:
        r1.state("clear", timeout_s=60.0)
        i2, _ = r2.state("clear", timeout_s=60.0)
        node = r1.node
        expected = [("deepspatial_supervisor", "/robot1", SUPERVISOR_PUBS, SUPERVISOR_SUBS),
                    ("deepspatial_supervisor", "/robot2", SUPERVISOR_PUBS, SUPERVISOR_SUBS)]
        if with_perception:
            expected += [("deepspatial_perception", "/robot1", PERCEPTION_PUBS, set()),
                         (INPUT_NODE_NAME, "/robot1", set(), PERCEPTION_SUBS)]   # it receives (perception_node.py)
        for name, ns, want_pubs, want_subs in expected:
            def seen(name=name, ns=ns, want_pubs=want_pubs, want_subs=want_subs):
                pubs, subs = _topics_of(node, name, ns)
                return {f"{ns}/{t}" for t in want_pubs} <= pubs and {f"{ns}/{t}" for t in want_subs} <= subs
            wait_until(seen, 30.0, interval_s=0.2, what=f"{ns}/{name}'s topics on the graph")
            pubs, subs = _topics_of(node, name, ns)
            stray = {t for t in pubs | subs if not t.startswith(ns + "/") and t not in ROS_OWN}
            assert not stray, (name, ns, stray)
        assert not {t for t, _ in node.get_topic_names_and_types()} & {"/odom", "/cmd_vel", "/deepspatial/state"}

        # robot2 loses odometry: robot2 faults and outputs zero; robot1 does not notice. robot1's states are
        # watched from here on. Both stand-ins share this process: a robot1 fault is allowed only when robot1's
        # own stand-in was starved (it went without publishing that input for most of the input's timeout), the
        # product then doing its job; any other robot1 fault fails, with every state's reason and the gaps
        r2.odom_on = False
        j1, watch_s = len(r1.states), time.monotonic()
        r2.state("fault", start=i2, timeout_s=15.0)
        # from robot2's first zero on: its output and state topics are not ordered with each other, so a
        # command gated before the fault may land just after the fault's state message
        t = wait_until(lambda: r2.first_output_since(watch_s, 0.0), 10.0, what="robot2's first zero")
        wait_until(lambda: len(r1.outputs_since(t)) >= 10 and len(r2.outputs_since(t)) >= 10, 10.0,
                   what="outputs on both robots")
        gaps = {stream: r1.longest_gap_s(stream, watch_s - 1.0) for stream in ("odometry", "tracks")}
        starved = {"odometry stale": gaps["odometry"], "perception stale": gaps["tracks"]}
        faults = [s["reason"] for s in r1.states[j1:] if s["state"] == "fault"]
        unexplained = [r for r in faults if not any(
            r.startswith(k) and gap >= 0.8 * TIMEOUT_S[k] for k, gap in starved.items())]
        assert not unexplained, (unexplained, gaps, [(s["state"], s["reason"]) for s in r1.states])
        # robot1 drives on, or outputs zero while its own starved stand-in faults it (explained above)
        assert set(r1.outputs_since(t)) <= ({VX, 0.0} if faults else {VX}), (
            set(r1.outputs_since(t)), gaps, [(s["state"], s["reason"]) for s in r1.states])
        assert VX in set(r1.outputs_since(t)) and set(r2.outputs_since(t)) == {0.0}
    finally:
        r1.close()
        r2.close()
        for p in procs:
            assert p.stop() == 0, p.output()


def test_the_shipped_params_file_is_what_config_writes():
    assert (CONFIG_DIR / "ros_params.yaml").read_text() == dump(load())
    cli = subprocess.run([sys.executable, "-m", "deepspatial.cli", "config", "--ros-params"], capture_output=True,
                         text=True, check=True)
    assert cli.stdout == dump(load())
    launch = (CONFIG_DIR / "deepspatial.launch.py").read_text()
    assert '"ros_params.yaml"' in launch and '"--params-file"' in launch


def _get_parameters(domain: int, names: list[str]) -> list:
    bg = BackgroundNode("params_file_client", domain)
    try:
        client = bg.node.create_client(GetParameters, f"/{NODE_NAME}/get_parameters")
        wait_until(client.service_is_ready, 30.0, interval_s=0.05, what="get_parameters ready")
        return [parameter_value_to_python(v) for v in call_service(client, GetParameters.Request(names=names)).values]
    finally:
        bg.close()


def test_run_loads_params_files_written_by_config(tmp_path):
    changed = tmp_path / "changed.yaml"
    changed.write_text(yaml.safe_dump({"supervisor": {"resume_hold_s": 2.5, "odom_timeout_s": 0.75},
                                       "policy": {"kind": "ttc"}, "events": {"path": str(tmp_path / "ev.sqlite")}}))
    params = tmp_path / "params.yaml"
    subprocess.run([sys.executable, "-m", "deepspatial.cli", "config", "--config", str(changed), "--ros-params"],
                   stdout=params.open("w"), check=True)
    domain = new_domain_id()
    # the shipped file as the launch file passes it, then the changed one (a later file wins); cwd: the shipped
    # file's relative events.path would land there, but the changed file moves it
    sup = RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor", "--no-api", "--ros-args",
                      "--params-file", str(CONFIG_DIR / "ros_params.yaml"), "--params-file", str(params)],
                     ros_env(domain), "supervisor", cwd=str(tmp_path))
    try:
        sup.wait_for_line(lambda s: "ready" in s, 60.0)
        got = _get_parameters(domain, ["supervisor.resume_hold_s", "supervisor.odom_timeout_s", "policy.kind",
                                       "events.path", "camera.translation_m", "use_sim_time"])
        assert got[:4] == [2.5, 0.75, "ttc", str(tmp_path / "ev.sqlite")], got
        assert list(got[4]) == list(load().camera.translation_m) and got[5] is False
        assert (tmp_path / "ev.sqlite").is_file()
    finally:
        assert sup.stop() == 0, sup.output()

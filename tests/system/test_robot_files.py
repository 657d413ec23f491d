"""The files a robot integrator installs: the launch file's command line run for real, the systemd unit
checked by ``systemd-analyze verify``, and the Nav2 lifecycle-manager params file."""
from __future__ import annotations

import importlib.util
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from supervisor.config import CONFIG_DIR

LAUNCH = CONFIG_DIR / "deepspatial.launch.py"
UNIT = CONFIG_DIR / "deepspatial.service"


def _launch_module():
    spec = importlib.util.spec_from_file_location("deepspatial_launch", LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_launch_arguments_make_the_command_line():
    launch = _launch_module()
    cmd = launch.command("/etc/p.yaml", namespace="/robot1", use_sim_time="true", managed="true",
                         log_level="debug", only="supervisor", executable="/opt/venv/bin/deepspatial")
    assert cmd == ["/opt/venv/bin/deepspatial", "run", "--only", "supervisor", "--managed", "--ros-args",
                   "--params-file", "/etc/p.yaml", "-p", "use_sim_time:=true", "--log-level", "debug",
                   "-r", "__ns:=/robot1"]
    plain = launch.command("/etc/p.yaml")
    assert "--managed" not in plain and "use_sim_time:=false" in plain and "-r" not in plain
    assert Path(plain[0]).name == "deepspatial"
    for name in ("namespace", "params_file", "use_sim_time", "managed", "log_level", "executable"):
        assert f'DeclareLaunchArgument("{name}"' in LAUNCH.read_text(), name


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_the_launch_command_runs_a_managed_node_in_its_namespace(tmp_path):
    """The command the launch file builds, run as it would run it: a managed supervisor under /robot1 that
    answers GetState (unconfigured) and logs at the level asked for."""
    pytest.importorskip("rclpy")
    from lifecycle_msgs.srv import GetState

    from testbed.ros_harness import BackgroundNode, RosProcess, call_service, new_domain_id, ros_env, wait_until

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "events": {"path": str(tmp_path / "events.sqlite")}, "api": {"enabled": False}}}}))
    launch = _launch_module()
    cmd = launch.command(str(params), namespace="/robot1", managed="true", log_level="debug", only="supervisor",
                         executable="deepspatial")
    assert cmd[:2] == ["deepspatial", "run"]
    domain = new_domain_id()
    proc = RosProcess(["-m", "deepspatial.cli", *cmd[1:]], ros_env(domain), "launched")
    bg = BackgroundNode("launch_probe", domain)
    try:
        client = bg.node.create_client(GetState, "/robot1/deepspatial_supervisor/get_state")
        wait_until(client.service_is_ready, 60.0, interval_s=0.05, what="/robot1/deepspatial_supervisor/get_state")
        assert call_service(client, GetState.Request()).current_state.label == "unconfigured"
        proc.wait_for_line(lambda s: "[DEBUG]" in s, 20.0)
    finally:
        bg.close()
        assert proc.stop() == 0, proc.output()


def test_the_systemd_unit_verifies():
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip("systemd-analyze is not installed here (no systemd)")
    text = UNIT.read_text()
    for line in ("StateDirectory=deepspatial", "EnvironmentFile=-/etc/deepspatial/ros.env", "UMask=0077",
                 "KillSignal=SIGINT"):
        assert line in text.splitlines(), line
    assert "Environment=ROS_DOMAIN_ID" not in text
    done = subprocess.run([tool, "verify", str(UNIT)], capture_output=True, text=True, timeout=60)
    # verify exits 0 on many problems it only warns about ("ignoring"): any output is a failure here
    assert done.returncode == 0 and not done.stderr.strip() and not done.stdout.strip(), (done.stdout, done.stderr)


def test_the_nav2_lifecycle_params_turn_the_bond_off_and_name_both_nodes():
    doc = yaml.safe_load((CONFIG_DIR / "nav2_lifecycle.yaml").read_text())
    (params,) = [v["ros__parameters"] for v in doc.values()]
    assert params["bond_timeout"] == 0.0 and params["autostart"] is True
    assert params["node_names"] == ["deepspatial_perception", "deepspatial_supervisor"]


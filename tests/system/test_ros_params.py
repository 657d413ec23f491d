"""The config as ROS parameters (supervisor/ros/ros_params.py, SPEC 6) on a real ``deepspatial run`` over DDS.

The run is a child process; this test is another node on the graph, calling the supervisor node's own
parameter services (what ``ros2 param get/set`` call). Start-up overrides (``--ros-args -p``) are
validated by the config model and reach the running service; a live set (``ros.live_parameters: true``) is
validated the same way (a bad value is refused with the model's reason and changes nothing, a restart-only
setting is read_only, a weakening change is refused); a PATCH over REST shows on the parameters. Under the
default config no set changes anything; descriptors carry the model's bounds (``ros2 param describe``).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
rclpy = pytest.importorskip("rclpy")


from supervisor.config import Config  # noqa: E402
from supervisor.ros.supervisor_node import NODE_NAME  # noqa: E402
from testbed.ros_harness import ParamClient, RosProcess, free_port, new_domain_id, ros_env, wait_until  # noqa: E402

TOKEN = "p" * 32
DEFAULT = Config()


def _config(tmp_path: Path, port: int) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({"events": {"path": str(tmp_path / "events.sqlite")},
                                    "api": {"enabled": True, "port": port}}))
    return path


def test_parameters_at_start_live_and_after_a_patch(tmp_path):
    port, domain = free_port(), new_domain_id()
    sup = RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor", "--config", str(_config(tmp_path, port)),
                      "--ros-args", "-p", "policy.kind:=ttc", "-p", "supervisor.resume_hold_s:=2",
                      "-p", "ros.live_parameters:=true"],
                     ros_env(domain, DEEPSPATIAL_API_TOKEN=TOKEN), "supervisor")
    client = None
    try:
        sup.wait_for_line(lambda s: "ready" in s, 60.0)
        client = ParamClient(domain, NODE_NAME)
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}/api/v1", timeout=5.0,
                            headers={"Authorization": f"Bearer {TOKEN}"})
        # start-up overrides: validated (an integer 2 is 2.0 s) and in force in the service
        name, hold, threshold = client.get("policy.kind", "supervisor.resume_hold_s", "collision.threshold_m")
        assert (name, hold, threshold) == ("ttc", 2.0, DEFAULT.collision.threshold_m) and isinstance(hold, float)
        cfg = http.get("/config").json()
        assert (cfg["policy"]["kind"], cfg["supervisor"]["resume_hold_s"]) == ("ttc", 2.0)
        assert client.get("detector.model_path") == [None]   # unset optional: a parameter with no value

        # a bad live set: refused with the model's reason, nothing changed
        [bad] = client.set(**{"collision.threshold_m": -1.0})
        assert not bad.successful and "collision.threshold_m" in bad.reason, bad
        [moved] = client.set(**{"events.path": str(tmp_path / "elsewhere.sqlite")})
        assert not moved.successful and "read-only" in moved.reason, moved             # restart-only
        for weaker in ({"policy.kind": "none"}, {"supervisor.odom_timeout_s": 60.0}):
            [r] = client.set(**weaker)
            assert not r.successful and "weakens supervision: needs a restart with the new config" in r.reason, r
        assert client.get("collision.threshold_m") == [DEFAULT.collision.threshold_m]
        assert http.get("/config").json()["collision"]["threshold_m"] == DEFAULT.collision.threshold_m

        # a good live set reaches the service (and its event log), atomically with its neighbour
        assert [r.successful for r in client.set(**{"policy.kind": "stop_circle",
                                                    "collision.threshold_m": 1})] == [True, True]
        wait_until(lambda: http.get("/config").json()["policy"]["kind"] == "stop_circle", 5.0,
                   what="the new policy over REST")
        assert http.get("/status").json()["policy"] == "stop_circle"
        wait_until(lambda: isinstance(client.get("collision.threshold_m")[0], float), 5.0,
                   what="the integer 1 shown as the model holds it, 1.0")
        reasons = [e["reason"] for e in http.get("/events", params={"kind": "config"}).json()["items"]]
        assert any("policy.kind" in r for r in reasons), reasons

        assert any("by ROS parameter" in r for r in reasons), reasons

        # a PATCH over REST shows on the parameters
        r = http.patch("/config", json={"collision": {"threshold_m": 1.2}})
        assert r.status_code == 200, r.text
        wait_until(lambda: client.get("collision.threshold_m") == [1.2], 5.0, what="the PATCH on the parameter")
        assert client.get("policy.kind") == ["stop_circle"]
        http.close()
        assert sup.stop() == 0, sup.output()
    finally:
        if client is not None:
            client.close()
        sup.stop()


@pytest.mark.parametrize("override, key", [("supervisor.resume_hold_s:=-1", "supervisor.resume_hold_s"),
                                           ("supervisor.no_such_key:=1", "supervisor.no_such_key"),
                                           ("policy.kind:=fastest", "policy.kind")])
def test_a_bad_start_up_override_is_a_start_error_naming_the_key(tmp_path, override, key):
    r = subprocess.run([sys.executable, "-m", "deepspatial.cli", "run", "--only", "supervisor", "--no-api",
                        "--config", str(_config(tmp_path, 0)), "--ros-args", "-p", override],
                       env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert f"ROS parameter: {key}" in r.stderr, r.stderr
    assert not (tmp_path / "events.sqlite").exists()   # refused before anything was built


def test_under_the_default_config_no_set_changes_supervision_and_descriptors_say_why(tmp_path):
    """ros.live_parameters is false by default: policy none or a 60 s odometry timeout is refused with a reason;
    restart-only parameters are described read_only, numeric ones with the model's range."""
    assert DEFAULT.ros.live_parameters is False
    domain = new_domain_id()
    sup = RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor", "--no-api",
                      "--config", str(_config(tmp_path, 0))], ros_env(domain), "supervisor")
    client = None
    try:
        sup.wait_for_line(lambda s: "ready" in s, 60.0)
        client = ParamClient(domain, NODE_NAME)
        for change in ({"policy.kind": "none"}, {"supervisor.odom_timeout_s": 60.0}, {"collision.threshold_m": 0.8}):
            [r] = client.set(**change)
            assert not r.successful and "ros.live_parameters is false" in r.reason, (change, r)
        [r] = client.set(**{"ros.cmd_out_topic": "elsewhere"})
        assert not r.successful and "read-only" in r.reason, r
        assert client.get("collision.threshold_m", "ros.live_parameters", "policy.kind", "supervisor.odom_timeout_s") \
            == [DEFAULT.collision.threshold_m, False, "paper", DEFAULT.supervisor.odom_timeout_s]
        out_topic, cmd_timeout, cycles, kind = client.describe("ros.cmd_out_topic", "supervisor.cmd_timeout_s",
                                                               "supervisor.release_cycles", "policy.kind")
        assert out_topic.read_only and not cmd_timeout.read_only and not kind.read_only
        [rng] = cmd_timeout.floating_point_range
        assert (rng.from_value, rng.to_value) == (0.0, 60.0)
        [irng] = cycles.integer_range
        assert (irng.from_value, irng.to_value) == (1, 1000)
        assert not kind.floating_point_range and not kind.integer_range
    finally:
        if client is not None:
            client.close()
        sup.stop()


def test_perception_alone_holds_the_parameters(tmp_path):
    """``--only perception`` has no supervisor service: the perception node holds the parameters (LiveConfig)."""
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (the detector model; make test sets it)")
    from supervisor.ros.perception_node import NODE_NAME as PERCEPTION

    domain = new_domain_id()
    perc = RosProcess(["-m", "deepspatial.cli", "run", "--only", "perception", "--config", str(_config(tmp_path, 0)),
                       "--ros-args", "-p", "prediction.horizons_s:=[2, 4]", "-p", "ros.live_parameters:=true"],
                      ros_env(domain), "perception")
    client = None
    try:
        perc.wait_for_line(lambda s: "ready" in s, 60.0)
        client = ParamClient(domain, PERCEPTION)
        assert client.get("prediction.horizons_s") == [[2.0, 4.0]]
        [bad] = client.set(**{"prediction.horizons_s": [1.0, 5.0]})
        assert not bad.successful and "read-only" in bad.reason, bad                  # restart-only
        [weaker] = client.set(**{"collision.alive_threshold_m": 0.3})
        assert not weaker.successful and "weakens supervision" in weaker.reason, weaker
        [good] = client.set(**{"collision.alive_threshold_m": 0.9})
        assert good.successful, good
        assert client.get("prediction.horizons_s", "collision.alive_threshold_m") == [[2.0, 4.0], 0.9]
        assert perc.stop() == 0, perc.output()
    finally:
        if client is not None:
            client.close()
        perc.stop()

"""An install next to apt ROS, without ROS: the wheel, built from this tree, installed without extras into a
fresh venv made with the machine's python3 (no rclpy there). Every command that does not need ROS works
(``--version``, ``config``, ``config --ros-params``, ``events summary`` on a log); ``run`` says in one line
what to source or install and exits non-zero; the config files travel in the wheel.

Cost: a venv and a pip install of the core dependencies (from pip's cache once fetched; minutes on a cold
cache). Marked ``install``: ``pytest -m 'not install'`` leaves it out.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

from supervisor.events.records import LogEvent
from supervisor.events.writer import EventWriter

pytestmark = [pytest.mark.install, pytest.mark.timeout(900)]
ROOT = Path(__file__).resolve().parents[2]


def _sh(*cmd, cwd=None, env=None, check=True, timeout=600) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if check and done.returncode != 0:
        raise AssertionError(f"{cmd} -> {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    python = shutil.which("python3")
    if python is None:
        pytest.skip("no python3 on PATH")
    _sh(sys.executable, "-m", "pip", "wheel", ROOT, "--no-deps", "-q", "-w", base / "dist")
    wheel = next((base / "dist").glob("deepspatial-*.whl"))
    # a clean environment: no ROS sourced, nothing of this tree on the path
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("ROS_", "AMENT_", "COLCON_", "PYTHON", "VIRTUAL_ENV", "DEEPSPATIAL_"))}
    _sh(python, "-m", "venv", base / "venv", env=env)
    _sh(base / "venv/bin/python", "-m", "pip", "install", "-q", "--disable-pip-version-check", wheel, env=env)
    return base, base / "venv/bin/deepspatial", env


def test_without_ros_the_offline_commands_work_and_run_says_what_to_source(installed, tmp_path):
    base, exe, env = installed
    py = base / "venv/bin/python"
    assert _sh(py, "-c", "import importlib.util as u; print(u.find_spec('rclpy'), u.find_spec('onnxruntime'))",
               cwd=tmp_path, env=env).stdout.split() == ["None", "None"]   # no extras: no ROS, no runtime

    assert _sh(exe, "--version", cwd=tmp_path, env=env).stdout.strip() == "deepspatial 0.1.0"
    cfg = yaml.safe_load(_sh(exe, "config", cwd=tmp_path, env=env).stdout)
    assert cfg["ros"]["odom_topic"] == "odom" and cfg["supervisor"]["odom_timeout_s"] == 0.5  # default.yaml found
    params = yaml.safe_load(_sh(exe, "config", "--ros-params", cwd=tmp_path, env=env).stdout)
    assert params["/**"]["ros__parameters"]["supervisor"]["cmd_timeout_s"] == 0.5

    db = tmp_path / "events.sqlite"
    log = EventWriter(db)
    log.start()
    log.record(LogEvent("transition", 1.0, "inputs ready", {"from": "starting", "to": "clear"}, state="clear"))
    log.close()
    summary = _sh(exe, "events", "summary", "--db", db, cwd=tmp_path, env=env)
    assert summary.returncode == 0 and summary.stdout.strip(), summary

    run = _sh(exe, "run", "--no-api", cwd=tmp_path, env=env, check=False, timeout=60)
    lines = [s for s in run.stderr.splitlines() if s.strip()]
    assert run.returncode == 2 and len(lines) == 1, run
    assert "source /opt/ros/jazzy/setup.bash" in lines[0] and "deepspatial[ros]" in lines[0], lines
    assert run.stdout == ""


def test_the_wheel_carries_the_config_files_and_a_clear_error_without_a_runtime(installed, tmp_path):
    base, exe, env = installed
    py = base / "venv/bin/python"
    share = Path(_sh(py, "-c", "from supervisor.config import CONFIG_DIR; print(CONFIG_DIR)", cwd=tmp_path,
                     env=env).stdout.strip())
    for name in ("default.yaml", "fastdds.xml", "ros_params.yaml", "nav2_lifecycle.yaml", "deepspatial.launch.py",
                 "deepspatial.service"):
        assert (share / name).is_file(), name
    assert "site-packages" in str(share)
    no_runtime = _sh(py, "-c", "from perception.detector import select_providers; select_providers(['auto'])",
                     cwd=tmp_path, env=env, check=False)
    assert no_runtime.returncode != 0 and "pip install 'deepspatial[cpu]'" in no_runtime.stderr, no_runtime


def test_the_wheel_ships_the_product_and_none_of_what_drives_it_in_tests(installed):
    base, _, _ = installed
    wheel = next((base / "dist").glob("deepspatial-*.whl"))
    tops = {name.split("/")[0] for name in zipfile.ZipFile(wheel).namelist() if not name.startswith("deepspatial-")}
    assert tops == {"perception", "policies", "supervisor", "api", "fleet", "sim", "deepspatial"}, tops
    names = zipfile.ZipFile(wheel).namelist()
    assert not [n for n in names if "ros_standins" in n or "ros_camera_publisher" in n], names

"""`ros2 launch` file for DeepSpatial on a robot: `deepspatial run` with the params file.

    ros2 launch /path/to/deepspatial.launch.py [namespace:=/robot1] [params_file:=FILE] [use_sim_time:=true]
        [managed:=true] [log_level:=debug] [only:=supervisor] [executable:=/opt/deepspatial/venv/bin/deepspatial]

`params_file` defaults to the ros_params.yaml next to this file (what `deepspatial config --ros-params` writes).
`managed:=true` makes the nodes lifecycle nodes for nav2_lifecycle_manager (config/nav2_lifecycle.yaml beside
this file: bond_timeout 0.0). `executable` defaults to the `deepspatial` beside the Python running `ros2 launch`
when there is one (a venv), else `deepspatial` on PATH.
DeepSpatial is a pip package, not an ament package, so this runs the `deepspatial` command as a process
(`launch.actions.ExecuteProcess`; no launch_ros needed). SIGINT from launch makes it publish zero and close the
event log.
"""
import os
import shutil
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
_BESIDE = os.path.join(os.path.dirname(sys.executable), "deepspatial")
DEFAULT_EXECUTABLE = _BESIDE if os.access(_BESIDE, os.X_OK) else (shutil.which("deepspatial") or "deepspatial")
_TRUE = ("true", "1", "yes", "on")


def command(params: str, namespace: str = "", use_sim_time: str = "false", managed: str = "false",
            log_level: str = "info", only: str = "", executable: str = DEFAULT_EXECUTABLE) -> list:
    """The `deepspatial run` command line for these argument values (the launch arguments, as strings)."""
    cmd = [executable, "run"]
    if only:
        cmd += ["--only", only]
    if managed.lower() in _TRUE:
        cmd += ["--managed"]
    cmd += ["--ros-args", "--params-file", params, "-p", f"use_sim_time:={str(use_sim_time.lower() in _TRUE).lower()}",
            "--log-level", log_level]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    return cmd


def _run(context):
    from launch.actions import ExecuteProcess
    from launch.substitutions import LaunchConfiguration

    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)
    cmd = command(arg("params_file"), arg("namespace"), arg("use_sim_time"), arg("managed"), arg("log_level"),
                  arg("only"), arg("executable"))
    return [ExecuteProcess(cmd=cmd, output="screen", sigterm_timeout="10")]


def generate_launch_description():
    # imported here: `command` stays importable (and tested) where the launch package is not installed
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=os.path.join(HERE, "ros_params.yaml")),
        DeclareLaunchArgument("namespace", default_value="", description="e.g. /robot1: every relative topic moves"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="follow /clock"),
        DeclareLaunchArgument("managed", default_value="false",
                              description="lifecycle nodes for nav2_lifecycle_manager (nav2_lifecycle.yaml)"),
        DeclareLaunchArgument("log_level", default_value="info", description="debug, info, warn, error, fatal"),
        DeclareLaunchArgument("only", default_value="", description="perception, supervisor or empty (both)"),
        DeclareLaunchArgument("executable", default_value=DEFAULT_EXECUTABLE,
                              description="the deepspatial command (absolute path: a venv need not be on PATH)"),
        OpaqueFunction(function=_run),
    ])

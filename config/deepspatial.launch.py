"""`ros2 launch` file for DeepSpatial on a robot: `deepspatial run` with the params file.

    ros2 launch /path/to/deepspatial.launch.py [params_file:=FILE] [namespace:=/robot1] [only:=supervisor]

`params_file` defaults to the ros_params.yaml next to this file (what `deepspatial config --ros-params` writes).
DeepSpatial is a pip package, not an ament package, so this runs the `deepspatial` command as a process
(`launch.actions.ExecuteProcess`; no launch_ros needed). SIGINT from launch makes it publish zero and close the
event log.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration

HERE = os.path.dirname(os.path.abspath(__file__))


def _run(context):
    params = LaunchConfiguration("params_file").perform(context)
    ns = LaunchConfiguration("namespace").perform(context)
    only = LaunchConfiguration("only").perform(context)
    cmd = [LaunchConfiguration("executable").perform(context), "run"]
    if only:
        cmd += ["--only", only]
    cmd += ["--ros-args", "--params-file", params]
    if ns:
        cmd += ["-r", f"__ns:={ns}"]
    return [ExecuteProcess(cmd=cmd, output="screen", sigterm_timeout="10")]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=os.path.join(HERE, "ros_params.yaml")),
        DeclareLaunchArgument("namespace", default_value=""),
        DeclareLaunchArgument("only", default_value="", description="perception, supervisor or empty (both)"),
        DeclareLaunchArgument("executable", default_value="deepspatial"),
        OpaqueFunction(function=_run),
    ])

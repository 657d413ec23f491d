"""The one-way data flow, enforced: the core imports no ROS, and imports point one way (SPEC 2)."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ROS = {"rclpy", "sensor_msgs", "geometry_msgs", "nav_msgs", "std_msgs", "visualization_msgs", "diagnostic_msgs",
       "builtin_interfaces"}
#: The rclpy edge: the only supervisor modules allowed to touch ROS.
EDGE = {"perception_node.py", "supervisor_node.py", "run.py", "ros_io.py", "markers.py", "ros_params.py"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def _modules(package: str):
    return sorted((ROOT / package).glob("*.py"))


@pytest.mark.parametrize("package, forbidden", [
    ("perception", {"supervisor", "policies", "api", "sim"} | ROS),
    ("policies", {"supervisor", "api", "sim"} | ROS),
    ("api", {"sim"} | ROS),
])
def test_package_imports_point_one_way(package, forbidden):
    bad = {p.name: sorted(_imports(p) & forbidden) for p in _modules(package) if _imports(p) & forbidden}
    assert not bad, f"{package} imports what it must not: {bad}"


def test_supervisor_logic_is_ros_free_and_only_the_cli_reaches_sim():
    bad_ros = {p.name: sorted(_imports(p) & ROS) for p in _modules("supervisor")
               if p.name not in EDGE and _imports(p) & ROS}
    assert not bad_ros, f"supervisor logic imports ROS: {bad_ros}"
    reach_sim = sorted(p.name for p in _modules("supervisor") if "sim" in _imports(p))
    assert reach_sim in ([], ["cli.py"]), f"only the CLI edge may import sim: {reach_sim}"

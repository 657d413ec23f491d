"""The house's import rule, checked over the source (SPEC 2, issue 12).

Floors, bottom up: ``perception`` -> ``policies`` -> ``supervisor`` -> ``api`` -> ``fleet`` -> ``sim`` -> ``deepspatial``
(the composition root: the CLI and the wiring of ``run``). An import may only point down a floor. ROS is
imported only by the edge, ``supervisor/ros/`` and the composition root. Every import counts, including those
inside functions, and no module imports itself round a circle. Beside the house: ``testbed/`` (what tests and
benchmarks share) and ``benchmarks/`` are never imported by the wheel's packages, and benchmarks import nothing
from ``tests/`` nor patch ``sys.path``.
"""
from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FLOORS = ("perception", "policies", "supervisor", "api", "fleet", "sim", "deepspatial")
ROS = {"rclpy", "sensor_msgs", "geometry_msgs", "nav_msgs", "std_msgs", "visualization_msgs", "diagnostic_msgs",
       "builtin_interfaces", "rcl_interfaces", "rosgraph_msgs", "lifecycle_msgs"}
#: The only places that may import ROS.
ROS_EDGE = ("supervisor.ros", "deepspatial")
#: Importable from a checkout, never shipped: the wheel's packages must not reach them.
OUTSIDE_THE_WHEEL = {"testbed", "benchmarks", "tests"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for floor in FLOORS for p in sorted((ROOT / floor).rglob("*.py"))}


def _imports(path: Path) -> set[str]:
    """Every absolute module name ``path`` imports, at any depth of the file (function bodies included)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}  # ``from pkg import module``
    return out


def _floor(module: str) -> int:
    return FLOORS.index(module.split(".")[0])


MODULES = _modules()
BENCHMARKS = sorted((ROOT / "benchmarks").glob("*.py"))
TESTBED = sorted((ROOT / "testbed").glob("*.py"))


def test_the_rule_sees_the_whole_house():
    assert len(MODULES) > 60 and {"deepspatial.cli", "supervisor.ros.supervisor_node", "api.child"} <= set(MODULES)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down_the_floors(module):
    up = sorted(m for m in _imports(MODULES[module])
                if m.split(".")[0] in FLOORS and _floor(m) > _floor(module))
    assert not up, f"{module} imports a floor above it: {up}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_ros_only_at_the_edge(module):
    ros = sorted(m for m in _imports(MODULES[module]) if m.split(".")[0] in ROS)
    assert not ros or module.startswith(ROS_EDGE), f"{module} is not at the ROS edge but imports {ros}"


def test_no_import_circles():
    graph = {m: {i for i in _imports(p) if i in MODULES and i != m} for m, p in MODULES.items()}
    # a package's __init__ is imported with each of its modules: an import of ``a.b`` reaches ``a`` too
    circles, state = [], {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = "open"
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                circles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_the_api_process_does_not_load_the_decision_core():
    """The API child serves snapshots: importing it must not pull in the supervisor core (nor its state
    machine, episode log or recorder), which would cost the API process memory and start-up for nothing."""
    import subprocess
    import sys

    code = ("import sys, api.child; "
            "loaded = sorted(m for m in ('supervisor.core', 'supervisor.machine', 'supervisor.episodes', "
            "'supervisor.recording.recorder') if m in sys.modules); print(loaded); assert not loaded, loaded")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_wheel_ships_the_floors_and_nothing_beside_them():
    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    assert {pattern.rstrip("*") for pattern in include} == set(FLOORS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_the_wheel_does_not_import_what_it_does_not_ship(module):
    outside = sorted(m for m in _imports(MODULES[module]) if m.split(".")[0] in OUTSIDE_THE_WHEEL)
    assert not outside, f"{module} imports {outside}, which the wheel does not ship"


def _patches_sys_path(path: Path) -> bool:
    return any(isinstance(n, ast.Attribute) and n.attr == "path" and isinstance(n.value, ast.Name)
               and n.value.id == "sys" for n in ast.walk(ast.parse(path.read_text(), str(path))))


@pytest.mark.parametrize("path", BENCHMARKS + TESTBED, ids=lambda p: f"{p.parent.name}.{p.stem}")
def test_benchmarks_and_testbed_import_nothing_from_tests(path):
    from_tests = sorted(m for m in _imports(path) if m.split(".")[0] == "tests")
    assert not from_tests, f"{path.relative_to(ROOT)} imports {from_tests}: shared helpers belong in testbed/"
    assert not _patches_sys_path(path), f"{path.relative_to(ROOT)} patches sys.path: run it with python -m"


def _long_functions(limit: int = 60) -> dict[str, str]:
    """Every product function over ``limit`` lines -> its docstring."""
    out = {}
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > limit:
                out[f"{module}:{node.lineno} {node.name}"] = ast.get_docstring(node) or ""
    return out


def test_at_most_five_long_functions_each_saying_why():
    """Issue 23: no product function over 60 lines but where splitting would hide the flow, each saying so."""
    long = _long_functions()
    assert len(long) <= 5, sorted(long)
    silent = [name for name, doc in long.items() if not any(w in doc.lower() for w in ("long", "60 lines"))]
    assert not silent, f"over 60 lines without saying why in the docstring: {silent}"

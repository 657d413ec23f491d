"""Shared test setup: isolated ROS environment defaults, and the real detector for the tests that need the model."""
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

os.environ.setdefault("ROS_LOG_DIR", str(ROOT / ".ros_log"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds.xml"))


def pytest_collection_modifyitems(items):
    """Under ``pytest -n 2 --dist loadgroup`` (pytest-xdist; ``make test`` runs one process): each test file
    stays on one worker (its module fixtures are made once: a PostgreSQL cluster, a venv, a browser), and every
    live-graph test (marker ``ros``) runs on the same worker, one after another. Two DDS graphs side by side on
    two cores starved each other's executors (live-graph tests failed in every such run)."""
    for item in items:
        group = "dds_graph" if item.get_closest_marker("ros") is not None else item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="module")
def detector():
    """The real default model (``DEEPSPATIAL_MODEL``); a test that asks for it is skipped where it is not set."""
    path = os.environ.get("DEEPSPATIAL_MODEL")
    if not path:
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    from perception.detector import Detector

    return Detector(path)

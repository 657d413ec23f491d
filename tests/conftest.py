"""Shared test setup: isolated ROS environment defaults, and the real detector for the tests that need the model."""
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

os.environ.setdefault("ROS_LOG_DIR", str(ROOT / ".ros_log"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds.xml"))


@pytest.fixture(scope="module")
def detector():
    """The real default model (``DEEPSPATIAL_MODEL``); a test that asks for it is skipped where it is not set."""
    path = os.environ.get("DEEPSPATIAL_MODEL")
    if not path:
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    from perception.detector import Detector

    return Detector(path)

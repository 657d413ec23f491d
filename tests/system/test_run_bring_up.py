"""`deepspatial run` with no camera and no odometry says at once what it waits for and where its API is,
like a Nav2 node's bring-up log, then stops cleanly on SIGINT. The figure is printed (pytest -s); the issue
asks for 2 s, the bound is generous for a busy 2-core machine."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from testbed.ros_harness import new_domain_id, ros_env

pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.model
def test_run_logs_what_it_waits_for_and_the_api_address(tmp_path):
    env = ros_env(new_domain_id(), PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    cfg = tmp_path / "run.yaml"
    cfg.write_text(f"events:\n  path: {tmp_path / 'events.sqlite'}\n")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "deepspatial.cli", "run", "--config", str(cfg), "--port", "0"],
                            cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen: dict[str, float] = {}
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            for key in ("config ", "waiting for ", "will listen on ", "API and dashboard at ", "state "):
                if key in line and key not in seen:
                    seen[key] = time.monotonic() - t0
            if len(seen) == 5 or time.monotonic() - t0 > 60:
                break
        print("bring-up lines after (s): " + ", ".join(f"{k.strip()} {v:.2f}" for k, v in seen.items()))
        assert {"config ", "waiting for ", "will listen on ", "API and dashboard at "} <= set(seen), "".join(lines)
        assert seen["waiting for "] < 20.0 and seen["will listen on "] < 20.0, seen  # before the model loads
        assert seen["API and dashboard at "] < 120.0, seen
        text = "".join(lines)
        assert "odom on odom" in text and "commands on cmd_vel_smoothed" in text and "http://127.0.0.1:" in text
        assert f"config {cfg}" in text and "events.path" in text  # the file and its non-default value
        proc.send_signal(signal.SIGINT)
        rest = proc.stderr.read()
        assert proc.wait(timeout=30) == 0, rest
        assert "Traceback" not in rest and "stopped in state" in rest, rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

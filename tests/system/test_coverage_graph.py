"""Where no camera sees, over a real DDS graph (issue 26): ``deepspatial run --only supervisor`` in its own process,
the navigation stand-in reversing at 0.3 m/s, the base stand-in recording ``cmd_vel``, and this test as perception:
tracks messages (no track) that carry each frame's camera view, odometry at 50 Hz.

With the front camera's view only, the reverse comes out scaled to ``coverage.unseen_speed_mps`` (0.1 m/s) and one
``unseen_ground`` row is in the SQLite log; once a rear camera's view (clear) comes too, the reverse passes as asked;
then a person stands 1 m behind (tokens through the real tracker and predictor, the robot reversing): it stops.
"""
from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(150)]
rclpy = pytest.importorskip("rclpy")

from nav_msgs.msg import Odometry  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from perception import codec  # noqa: E402
from perception.types import Box, CameraView, Frame, RobotState, Token  # noqa: E402
from supervisor.config import Config  # noqa: E402
from supervisor.perception_factory import build_pipeline  # noqa: E402
from supervisor.ros import ros_io  # noqa: E402
from testbed.ros_harness import BackgroundNode, RosProcess, new_domain_id, ros_env, wait_until  # noqa: E402
from testbed.fake_robot import STATE_LOG_QOS  # noqa: E402
from tests.system.test_supervisor_node import _rows, _wait_rows  # noqa: E402

VX = -0.3
HALF_FOV = math.radians(43.5)


class Perception:
    """Tracks messages at 30 Hz, front and (when ``rear_on``) rear camera in turn, each with its view; odometry."""

    def __init__(self, domain: int) -> None:
        self._bg = BackgroundNode("coverage_driver", domain)
        n = self._bg.node
        self.rear_on = False
        self.person_behind = False
        self.pipeline = build_pipeline(Config())
        self.states: list[dict] = []
        self._lock = threading.Lock()
        self._tick = 0
        self.tracks_pub = n.create_publisher(String, "/deepspatial/tracks", ros_io.DATA_QOS)
        self.odom_pub = n.create_publisher(Odometry, "/odom", ros_io.DATA_QOS)
        n.create_subscription(String, "/deepspatial/state", self._on_state, STATE_LOG_QOS)
        n.create_timer(1 / 30, self._publish_tracks)
        n.create_timer(0.02, self._publish_odom)

    def _on_state(self, m: String) -> None:
        with self._lock:
            self.states.append(json.loads(m.data))

    def state_now(self) -> str:
        with self._lock:
            return self.states[-1]["state"] if self.states else ""

    def _publish_tracks(self) -> None:
        self._tick += 1
        rear = self.rear_on and self._tick % 2 == 0
        t = time.time()
        view = CameraView("rear" if rear else "front", t, 0.0, 0.0, math.pi if rear else 0.0, HALF_FOV, 6.0)
        # the robot reversing at the asked speed; a person 1 m behind it when ``person_behind``
        tokens = [Token("person", 0.9, Box(320, 240, 80, 200), t, position_cam=(0.0, 0.0, 1.0),
                        position=(-1.0, 0.0, 0.9))] if self.person_behind else []
        frame = self.pipeline.step(tokens, t, RobotState(0.0, 0.0, 0.0, VX, 0.0, t))
        frame = dataclasses.replace(frame, view=view)
        self.tracks_pub.publish(String(data=json.dumps(codec.encode_frame(frame))))

    def _publish_odom(self) -> None:
        m = Odometry()
        ros_io.s_to_stamp(time.time(), m.header.stamp)
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        m.pose.pose.orientation.w = 1.0
        self.odom_pub.publish(m)

    def close(self) -> None:
        self._bg.close()


def _outputs(base: RosProcess, since_s: float) -> list[float]:
    """linear.x of every cmd_vel the base received after ``since_s`` (zeros included)."""
    out = []
    for line in list(base.lines):
        if line.startswith("{"):
            d = json.loads(line)
            if "v" in d and d["t"] >= since_s:
                out.append(d["v"][0])
    return out


def test_a_reverse_unseen_by_any_camera_is_slowed_and_logged_and_passes_once_a_rear_camera_sees(tmp_path: Path):
    db = tmp_path / "events.sqlite"
    cfg = tmp_path / "config.yaml"
    cfg.write_text(yaml.safe_dump({"events": {"path": str(db)}, "api": {"enabled": False}}))
    env = ros_env(new_domain_id())
    procs = {
        "supervisor": RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor", "--no-api",
                                  "--config", str(cfg)], env, "supervisor"),
        "nav": RosProcess(["-m", "testbed.ros_standins", "nav", "--vx", str(VX), "--wz", "0.0"], env, "nav"),
        "base": RosProcess(["-m", "testbed.ros_standins", "base"], env, "base"),
    }
    drv = Perception(int(env["ROS_DOMAIN_ID"]))
    try:
        wait_until(lambda: drv.state_now() == "clear", 40.0, interval_s=0.05, what="the supervisor clear")
        t_clear = time.time()
        # front view only: every moving output is the reverse scaled to 0.1 m/s, never faster
        wait_until(lambda: len([x for x in _outputs(procs["base"], t_clear) if x != 0.0]) >= 20, 15.0,
                   interval_s=0.05, what="20 moving outputs with the front camera only")
        moving = [x for x in _outputs(procs["base"], t_clear) if x != 0.0]
        assert all(x == pytest.approx(-0.1, abs=1e-6) for x in moving), moving
        rows = _wait_rows(db, "unseen_ground")
        row = rows[0]
        detail = json.loads(row["detail"])
        assert "behind" in row["reason"] and detail["direction"] == "behind" and detail["mode"] == "slow"
        assert detail["in"]["linear_x"] == pytest.approx(VX, abs=1e-3)
        assert detail["out"]["linear_x"] == pytest.approx(-0.1, abs=1e-6)

        # a rear camera's view too, nothing in it: the reverse passes as Nav2 asked
        drv.rear_on = True
        t_rear = time.time()
        wait_until(lambda: len([x for x in _outputs(procs["base"], t_rear) if x < -0.29]) >= 20, 15.0,
                   interval_s=0.05, what="20 outputs at the asked speed once the rear camera sees")
        settled = [x for x in _outputs(procs["base"], t_rear) if x != 0.0]
        first = next(i for i, x in enumerate(settled) if x < -0.29)
        assert all(x == pytest.approx(VX, abs=1e-3) for x in settled[first:]), settled[first:]
        assert len(_rows(db, "unseen_ground")) == len(rows)   # one event a run of limited commands: none since

        # a person stands 1 m behind, seen by the rear camera: the predicted collision stops the reverse
        drv.person_behind = True
        wait_until(lambda: drv.state_now() == "stopped", 10.0, interval_s=0.05, what="stopped for the person behind")
        t_stop = time.time()
        wait_until(lambda: len(_outputs(procs["base"], t_stop + 0.2)) >= 5, 10.0, interval_s=0.05,
                   what="outputs while stopped")
        assert all(x == 0.0 for x in _outputs(procs["base"], t_stop + 0.2)) and drv.state_now() == "stopped"
    finally:
        drv.close()
        for p in procs.values():
            p.stop()

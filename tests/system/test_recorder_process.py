"""The episode recorder's own process (supervisor/recording/process.py) through a real DDS graph.

Children: ``deepspatial run --only supervisor`` with two cameras (``cameras: front, rear``) and the API on,
the navigation and base stand-ins. This test process is perception (tracks + odometry, the real tracker)
and both cameras (10 Hz colour images, each camera its own grey level). The recorder child subscribes the
cameras itself; an episode the supervisor opens must get a recording with both cameras' frames, and killing
that child must leave the gate gating while /status reports it (and a new child is started).
"""
from __future__ import annotations

import os
import signal
import sqlite3
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
rclpy = pytest.importorskip("rclpy")

from sensor_msgs.msg import Image  # noqa: E402

from supervisor.ros import ros_io  # noqa: E402
from supervisor.recording.reading import read_recording  # noqa: E402
from testbed.ros_harness import RosProcess, free_port, new_domain_id, ros_env, wait_until  # noqa: E402
from tests.system.test_supervisor_node import Driver, Records, _person  # noqa: E402

GREY = {"front": 60, "rear": 200}   # each camera's image, told apart in the recording's JPEGs


def _camera(name: str) -> dict:
    return {"color_topic": f"test_{name}/color", "depth_topic": f"test_{name}/depth",
            "camera_info_topic": f"test_{name}/info"}


def _config(tmp_path: Path, port: int) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({
        "events": {"path": str(tmp_path / "events.sqlite")}, "api": {"enabled": True, "port": port},
        "cameras": {name: _camera(name) for name in GREY},
        "recording": {"before_s": 2.0, "after_s": 1.0, "frame_hz": 5.0}}))
    return path


class CameraDriver(Driver):
    """The perception driver, plus both cameras' colour images at 10 Hz."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain)
        self.images = {name: self.node.create_publisher(Image, _camera(name)["color_topic"], ros_io.SENSOR_QOS)
                       for name in GREY}
        self.node.create_timer(0.1, self._publish_images)

    def _publish_images(self) -> None:
        t = time.time()
        for name, pub in self.images.items():
            msg = Image()
            ros_io.numpy_to_image(np.full((48, 64, 3), GREY[name], np.uint8), "rgb8", msg)
            ros_io.s_to_stamp(t, msg.header.stamp)
            pub.publish(msg)


def _status(port: int) -> dict:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/api/v1/status", timeout=2.0).json()
    except httpx.HTTPError:
        return {}


def _recorded_episode(db: Path):
    """The first collision row whose recording is on disk: (row, path), or None."""
    if not db.exists():
        return None
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    conn.row_factory = sqlite3.Row
    try:
        rows = conn.execute("SELECT * FROM events WHERE kind = 'collision' AND recording IS NOT NULL").fetchall()
    except sqlite3.OperationalError:  # the schema is being made
        return None
    finally:
        conn.close()
    for row in rows:
        if Path(row["recording"]).is_file():
            return row, Path(row["recording"])
    return None


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("recorder_process")
    port = free_port()
    domain = new_domain_id()
    env = ros_env(domain)
    procs = {
        "supervisor": RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor",
                                  "--config", str(_config(tmp_path, port))], env, "supervisor"),
        "nav": RosProcess(["-m", "testbed.ros_standins", "nav"], env, "nav"),
        "base": RosProcess(["-m", "testbed.ros_standins", "base"], env, "base"),
    }
    drv = CameraDriver(domain)
    try:
        drv.state("clear", timeout_s=90.0)
        wait_until(lambda: _status(port).get("recordings", {}).get("process_running"), 60.0, interval_s=0.2,
                   what="the recorder process to run: " + procs["supervisor"].output(20))
        # READY says the child's subscriptions exist, not that DDS has matched them with these cameras yet
        # (CI once opened the episode first and got one frame per camera): wait until frames flow to it
        wait_until(lambda: all(pub.get_subscription_count() >= 1 for pub in drv.images.values())
                   and _status(port).get("recordings", {}).get("frames_received", 0) >= 2 * len(GREY), 60.0,
                   interval_s=0.2, what="the recorder process to receive both cameras' frames")
        yield tmp_path, port, drv, Records(procs["nav"], procs["base"]), procs
    finally:
        drv.close()
        for p in procs.values():
            p.stop()


def test_an_episode_gets_a_recording_with_every_cameras_frames(graph):
    tmp_path, port, drv, rec, procs = graph
    drv.pipeline.reset()
    t0 = time.time()
    # a person walking at the robot at 1 m/s from 4 m: a collision predicted, stop, an episode opens
    drv.scene = lambda t: [_person(max(1.0, 4.0 - 1.0 * (t - t0)), 0.0, t)]
    drv.state("stopped", timeout_s=15.0)
    row, path = wait_until(lambda: _recorded_episode(tmp_path / "events.sqlite"), 30.0, interval_s=0.2,
                           what="an episode whose recording is on disk: " + procs["supervisor"].output(20))
    drv.scene = lambda t: []
    recording = read_recording(path)
    by_camera = {name: [t for t, cam in zip(recording.frame_log_ns, recording.frame_cameras) if cam == name]
                 for name in GREY}
    # 5 Hz kept of 10 Hz offered, over before_s + after_s = 3 s (the frames before the first image are none)
    assert all(len(stamps) >= 5 for stamps in by_camera.values()), by_camera
    assert set(recording.frame_topics) == {"/test_front/color/compressed", "/test_rear/color/compressed"}
    start = row["start_s"]
    assert all(start - 2.0 - 0.01 <= ns * 1e-9 <= start + 1.0 + 0.01 for ns in recording.frame_log_ns)
    # each frame is its own camera's picture
    from io import BytesIO

    from PIL import Image as PILImage
    for (_, jpeg), cam in zip(recording.frames, recording.frame_cameras):
        assert abs(float(np.asarray(PILImage.open(BytesIO(jpeg))).mean()) - GREY[cam]) < 10
    # and the gate's side of it: the navigation data the parent sent, merged by stamp
    assert recording.odom and recording.scenes and recording.cmd_in and recording.states
    assert row["start_s"] >= t0
    print(f"recording {path.name}: {', '.join(f'{k} {len(v)} frames' for k, v in by_camera.items())}, "
          f"{len(recording.odom)} odometry, {len(recording.cmd_in)} commands")


def test_every_thread_of_the_recorder_process_runs_at_idle_priority_and_the_gate_does_not(graph):
    tmp_path, port, drv, rec, procs = graph
    pid = _status(port)["recordings"]["process_pid"]
    threads = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    assert len(threads) > 3   # its Python threads and Fast DDS's, all started after the priority was set
    assert {os.sched_getscheduler(t) for t in threads} == {os.SCHED_IDLE}
    gate = int(next(line.split()[1] for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                    if line.startswith("PPid:")))
    nice = min(19, os.getpriority(os.PRIO_PROCESS, gate) + 10)   # recording.nice below the gate's
    assert {os.getpriority(os.PRIO_PROCESS, t) for t in threads} == {nice}
    assert os.sched_getscheduler(gate) == os.SCHED_OTHER


def test_killing_the_recorder_process_leaves_the_gate_gating_and_status_reports_it(graph):
    tmp_path, port, drv, rec, procs = graph
    drv.scene = lambda t: []
    drv.state("clear", start=len(drv.states) - 1, timeout_s=15.0)
    before = _status(port)["recordings"]
    os.kill(before["process_pid"], signal.SIGKILL)
    t_kill = time.time()
    st = wait_until(lambda: (lambda r: r if r.get("process_exit_code") == -signal.SIGKILL else None)(
        _status(port).get("recordings", {})), 10.0, interval_s=0.05, what="/status to report the dead recorder")
    print(f"after the kill: {st}")
    # the gate never noticed: commands sent after the kill are answered with themselves
    outs = wait_until(lambda: (lambda o: o if len(o) >= 20 else None)(
        [o for o in rec.outputs(t_kill) if rec.seq(o) is not None]), 15.0, what="commands passing after the kill")
    assert len(outs) >= 20
    assert _status(port)["state"] == "clear"
    # and a new child is started, which records again
    again = wait_until(lambda: (lambda r: r if r.get("process_running") and r.get("process_restarts", 0) >= 1
                                else None)(_status(port).get("recordings", {})), 30.0, interval_s=0.2,
                       what="a new recorder process")
    assert again["process_pid"] != before["process_pid"]

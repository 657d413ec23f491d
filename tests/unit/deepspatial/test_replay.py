"""`deepspatial replay BAG`: a rosbag2 written by rosbags' writer from the simulator's rendered frames (colour,
depth, camera info, odometry, commands) replays to the same episodes as the live run it was recorded from; a
bag without commands replays with the constant command; an unreadable encoding is one clear error, exit 2."""
import math
import os
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from perception.types import Intrinsics
from sim.runner import RunConfig, run
from sim.sensors.camera import SceneObject, SyntheticCamera
from sim.sensors.camera_sensor import CameraSensor
from sim.sensors.sprites import SPRITES
from sim.sensors.token_sensor import CameraMount
from sim.world import scenarios
from sim.world.world import Cmd
from supervisor.build import build_service
from supervisor.config import Config, merge
from supervisor.gate import Command
from supervisor.perception_factory import build_frame_processor
from supervisor.recording import messages as m
from supervisor.recording.messages import TYPESTORE

pytestmark = pytest.mark.model
T = TYPESTORE.types
TOPICS = {"color": "/camera/camera/color/image_raw", "depth": "/camera/camera/aligned_depth_to_color/image_raw",
          "info": "/camera/camera/color/camera_info", "odom": "/odom", "cmd": "/cmd_vel_smoothed"}
TYPES = {"color": "sensor_msgs/msg/Image", "depth": "sensor_msgs/msg/Image", "info": "sensor_msgs/msg/CameraInfo",
         "odom": "nav_msgs/msg/Odometry", "cmd": "geometry_msgs/msg/Twist"}


@pytest.fixture(scope="module")
def detector():
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    from deepspatial.model_store import open_detector

    return open_detector(Config().detector)


def _image(t_s, a: np.ndarray, encoding: str):
    a = np.ascontiguousarray(a)
    return T["sensor_msgs/msg/Image"](header=m.header(t_s, "camera_color_optical_frame"), height=a.shape[0],
                                      width=a.shape[1], encoding=encoding, is_bigendian=0, step=a.strides[0],
                                      data=a.view(np.uint8).reshape(-1))


def _info(t_s, k: Intrinsics):
    z = np.zeros
    return T["sensor_msgs/msg/CameraInfo"](
        header=m.header(t_s, "camera_color_optical_frame"), height=k.height, width=k.width,
        distortion_model="plumb_bob", d=z(5), k=np.array([k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1], float), r=z(9),
        p=z(12), binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


class RenderOnly:
    """The simulator's camera, rendering only: the images go to the bag and the live front end."""

    def __init__(self, camera, mount):
        self.sensor = CameraSensor(camera, detector=None, mount=mount)
        self.frames = {}

    def observe(self, truth, odom, actors, stamp_s):
        objects = [SceneObject(a.class_name, (a.position[0], a.position[1], a.height_m / 2.0), a.height_m)
                   for a in actors if a.class_name in SPRITES]
        self.frames[stamp_s] = self.sensor.camera.render(objects, self.sensor.camera_pose(truth), stamp_s)
        return ()


class LiveRecorded:
    """The live run: the real front end and supervisor on the simulator's time, every input also bagged."""

    def __init__(self, cfg, detector, writer, conns, camera_sensor, commands=True, colour_encoding="rgb8"):
        self.t = 0.0
        self.service = build_service(cfg, clock=lambda: self.t)
        self.service.start()
        self.processor = build_frame_processor(cfg, detector)
        self.w, self.c, self.cam = writer, conns, camera_sensor
        self.commands, self.encoding = commands, colour_encoding

    @property
    def state(self):
        return self.service.state.value

    def _write(self, kind, t_s, msg):
        self.w.write(self.c[kind], int(round(t_s * 1e9)), TYPESTORE.serialize_cdr(msg, TYPES[kind]))

    def __call__(self, requested, frame, odom, t):
        self.t = t
        if odom is not None:
            self._write("odom", t, m.odometry((odom.stamp_s, odom.x, odom.y, odom.yaw, odom.v_mps, odom.w_radps)))
            self.processor.on_odom(odom)
            self.service.on_odom(odom)
        if frame is not None:
            rgbd = self.cam.frames.pop(frame.stamp_s)
            self._write("info", t + 1e-6, _info(frame.stamp_s, rgbd.intrinsics))
            self._write("color", t + 1e-6, _image(frame.stamp_s, rgbd.color, self.encoding))
            self._write("depth", t + 1e-6, _image(frame.stamp_s, rgbd.depth_mm, "16UC1"))
            out = self.processor.process(rgbd.color, rgbd.depth_mm, rgbd.intrinsics, frame.stamp_s)
            self.service.on_image(frame.stamp_s, rgbd.color)
            if out is not None:
                self.service.on_frame(out.tracks, out.forecasts, out.robot, out.stamp_s, out.timings_ms)
        cmd = Command(linear_x=requested.v_mps, angular_z=requested.w_radps)
        if self.commands:
            self._write("cmd", t + 2e-6, m.twist(t, cmd.as_tuple(), False))
        self.service.tick(t)
        out = self.service.on_command(cmd, t)
        return Cmd(out.linear_x, out.angular_z)


def _record(tmp_path, name, detector, duration_s=12.0, commands=True, colour_encoding="rgb8",
            storage=StoragePlugin.SQLITE3):
    cfg = merge(Config(), {"events": {"path": str(tmp_path / f"{name}_live.sqlite")}})
    scenario = scenarios.get("crossing_collide")
    camera = SyntheticCamera(seed=1)
    k = camera.intrinsics
    mount = CameraMount.from_config(cfg.camera, hfov_deg=math.degrees(2 * math.atan(k.width / 2 / k.fx)),
                                    vfov_deg=math.degrees(2 * math.atan(k.height / 2 / k.fy)),
                                    width_px=k.width, height_px=k.height)
    sensor = RenderOnly(camera, mount)
    bag = tmp_path / name
    with Writer(bag, version=9, storage_plugin=storage) as w:
        conns = {kind: w.add_connection(TOPICS[kind], TYPES[kind], typestore=TYPESTORE)
                 for kind in TOPICS if commands or kind != "cmd"}
        live = LiveRecorded(cfg, detector, w, conns, sensor, commands, colour_encoding)
        if colour_encoding == "rgb8":
            run(scenario, live, RunConfig(seed=0, camera_hz=10.0, duration_s=duration_s, mount=mount), sensor=sensor)
        else:  # one frame is enough to be refused
            run(scenario, live, RunConfig(seed=0, camera_hz=10.0, duration_s=0.5, mount=mount), sensor=sensor)
        live.service.close()
    return bag, live.service


def _episodes(history):
    return [(e["track_id"], e["horizon_s"], round(e["start_s"], 3), e["decision"])
            for e in history.query(kind="collision", limit=1000)]


def test_a_recorded_bag_replays_to_the_live_runs_episodes(tmp_path, detector):
    from deepspatial.replay import replay

    bag, live = _record(tmp_path, "crossing", detector)
    expected = _episodes(live.history)
    assert len(expected) >= 2, expected  # the crossing person makes a stop
    result = replay(bag, Config(), detector, tmp_path / "replay.sqlite")
    from supervisor.events.reader import EventReader

    assert not result.constant_command and result.frames >= 100 and result.stops >= 1
    assert _episodes(EventReader(result.db)) == expected
    again = replay(bag, Config(), detector, tmp_path / "again.sqlite")  # same bag, same events
    assert _episodes(EventReader(again.db)) == expected
    recs = [e["recording"] for e in EventReader(result.db).query(kind="collision", limit=100)]
    assert all(recs) and all(Path(r).is_file() for r in recs)
    assert result.summary_path.is_file()


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_a_bag_without_commands_replays_with_the_constant_command(tmp_path, detector, storage):
    from deepspatial.replay import replay
    from supervisor.events.reader import EventReader

    bag, live = _record(tmp_path, "nocmd", detector, duration_s=6.0, commands=False, storage=storage)
    result = replay(bag, Config(), detector, tmp_path / "replay.sqlite", cmd_hz=20.0, constant_cmd_mps=0.25)
    assert result.constant_command and result.commands >= 0.9 * 20 * 6.0 and result.frames >= 50
    if storage is StoragePlugin.MCAP:  # the bag's own .mcap file, opened bare, replays the same
        (bare,) = bag.glob("*.mcap")
        again = replay(bare, Config(), detector, tmp_path / "bare.sqlite", cmd_hz=20.0, constant_cmd_mps=0.25)
        assert _episodes(EventReader(again.db)) == _episodes(EventReader(result.db))
        assert again.frames == result.frames


def test_an_unreadable_encoding_is_one_clear_error_and_exit_2(tmp_path, detector, capsys):
    from deepspatial.cli import main

    bag, _ = _record(tmp_path, "yuv", detector, colour_encoding="yuv422")
    assert main(["replay", str(bag), "--fast", "--db", str(tmp_path / "r.sqlite")]) == 2
    err = capsys.readouterr().err
    assert err.count("deepspatial: replay:") == 1 and "unsupported colour encoding 'yuv422'" in err, err
    assert main(["replay", str(tmp_path / "nothing"), "--fast"]) == 2
    assert "no such bag" in capsys.readouterr().err

"""`deepspatial replay`'s inputs and what it says about them: the bag's duration from its metadata, progress
when paced, the topics a bag lacks (an episode recording named as one), a folder that is not a bag."""
import io
import os

import numpy as np
import pytest
from rosbags.rosbag2 import Writer

from supervisor.config import Config
from supervisor.recording import messages as m
from supervisor.recording.bagfile import write_mcap
from supervisor.recording.messages import TYPESTORE

T = TYPESTORE.types
R = Config().ros
BAG_S = 12.0


def _image(t_s, a, encoding):
    a = np.ascontiguousarray(a)
    return T["sensor_msgs/msg/Image"](header=m.header(t_s, "camera_color_optical_frame"), height=a.shape[0],
                                      width=a.shape[1], encoding=encoding, is_bigendian=0, step=a.strides[0],
                                      data=a.view(np.uint8).reshape(-1))


def _info(t_s, w=64, h=48):
    z = np.zeros
    return T["sensor_msgs/msg/CameraInfo"](
        header=m.header(t_s, "camera_color_optical_frame"), height=h, width=w, distortion_model="plumb_bob",
        d=z(5), k=np.array([50.0, 0, w / 2, 0, 50.0, h / 2, 0, 0, 1]), r=z(9), p=z(12), binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def _small_bag(path, kinds=("color", "depth", "info", "odom")):
    """A 12 s rosbag2 starting at time 0 (as a simulated run's does): odometry at 2 Hz, a frame every 3 s."""
    topics = {"color": (R.color_topic, "sensor_msgs/msg/Image"), "depth": (R.depth_topic, "sensor_msgs/msg/Image"),
              "info": (R.camera_info_topic, "sensor_msgs/msg/CameraInfo"),
              "odom": (R.odom_topic, "nav_msgs/msg/Odometry")}
    with Writer(path, version=9) as w:
        conns = {k: w.add_connection(topics[k][0], topics[k][1], typestore=TYPESTORE) for k in kinds}

        def put(kind, t, msg):
            if kind in conns:
                w.write(conns[kind], int(round(t * 1e9)), TYPESTORE.serialize_cdr(msg, topics[kind][1]))

        for i in range(int(BAG_S * 2) + 1):
            t = i * 0.5
            put("odom", t, m.odometry((t, 0.1 * t, 0.0, 0.0, 0.1, 0.0)))
            if i % 6 == 0:
                put("info", t + 1e-6, _info(t))
                put("color", t + 1e-6, _image(t, np.full((48, 64, 3), 90, np.uint8), "rgb8"))
                put("depth", t + 1e-6, _image(t, np.full((48, 64), 3000, np.uint16), "16UC1"))
    return path


@pytest.fixture(scope="module")
def detector():
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    from deepspatial.model_store import open_detector

    return open_detector(Config().detector)


@pytest.mark.model
def test_the_duration_is_the_bags_and_a_paced_replay_shows_progress(tmp_path, detector):
    from deepspatial.replay import replay

    bag = _small_bag(tmp_path / "small")
    out = io.StringIO()
    result = replay(bag, Config(), detector, tmp_path / "r.sqlite", rate=40.0, out=out)
    assert result.duration_s == pytest.approx(BAG_S, abs=0.01)  # not 0.0 for a bag whose clock starts at 0
    lines = out.getvalue().splitlines()
    assert lines and lines[-1].startswith(f"replay: {BAG_S:.1f} / {BAG_S:.1f} s of bag"), lines
    quiet = io.StringIO()
    fast = replay(bag, Config(), detector, tmp_path / "f.sqlite", rate=None, out=quiet)
    assert fast.duration_s == pytest.approx(BAG_S, abs=0.01) and quiet.getvalue() == ""


@pytest.mark.model
def test_a_bag_without_depth_names_what_is_missing_and_offers_no_useless_remap(tmp_path, capsys, detector):
    from deepspatial.cli import main

    bag = _small_bag(tmp_path / "nodepth", kinds=("color", "info", "odom"))
    assert main(["replay", str(bag), "--fast", "--db", str(tmp_path / "r.sqlite")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"depth {R.depth_topic}" in err and "--topic" not in err, err
    assert "camera_info" not in err and "odom " not in err  # only what is missing


@pytest.mark.model
def test_an_episode_recording_is_named_as_one_for_review_not_replay(tmp_path, capsys, detector):
    from deepspatial.cli import main

    episode = tmp_path / "episode_3.mcap"
    write_mcap(episode, [(R.color_topic + "/compressed", "sensor_msgs/msg/CompressedImage", 0.1 * i,
                          m.compressed_image(0.1 * i, np.zeros((48, 64, 3), np.uint8), 80)) for i in range(3)]
               + [(R.odom_topic, "nav_msgs/msg/Odometry", 0.1 * i, m.odometry((0.1 * i, 0, 0, 0, 0, 0)))
                  for i in range(3)]
               + [("/deepspatial/state", "std_msgs/msg/String", 0.0, m.text({"state": "active"}))])
    assert main(["replay", str(episode), "--fast", "--db", str(tmp_path / "r.sqlite")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "episode recording" in err and "not for replay" in err
    assert f"depth {R.depth_topic}" in err and f"camera_info {R.camera_info_topic}" in err


def test_a_folder_that_is_not_a_bag_says_so(tmp_path, capsys):
    from deepspatial.cli import main

    (tmp_path / "photos").mkdir()
    assert main(["replay", str(tmp_path / "photos"), "--fast"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"deepspatial: replay: {tmp_path / 'photos'}: not a rosbag2 folder (no metadata.yaml); " \
                  "give the bag's folder or an .mcap file"

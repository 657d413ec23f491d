"""`deepspatial replay` on a bag with what it cannot use (issue 28): NaN odometry, truncated and empty images,
a camera info with no focal length, bytes that do not deserialize, and a colour stream that runs ahead of its
depth. Each is skipped and counted in the summary, never a traceback; images waiting for their pair stay
bounded. A real rosbag2 (rosbags' writer), the real detector and the real supervisor over a real SQLite log."""
import json
import math

import numpy as np
import pytest
from rosbags.rosbag2 import Writer

from deepspatial.replay import PAIR_WAIT, replay
from perception.types import Intrinsics
from supervisor.config import Config
from supervisor.recording import messages as m
from supervisor.recording.messages import TYPESTORE

pytestmark = pytest.mark.model
T = TYPESTORE.types
TOPICS = {"color": "/camera/camera/color/image_raw", "depth": "/camera/camera/aligned_depth_to_color/image_raw",
          "info": "/camera/camera/color/camera_info", "odom": "/odom"}
TYPES = {"color": "sensor_msgs/msg/Image", "depth": "sensor_msgs/msg/Image", "info": "sensor_msgs/msg/CameraInfo",
         "odom": "nav_msgs/msg/Odometry"}
K = Intrinsics(80.0, 80.0, 40.0, 30.0, 80, 60)


@pytest.fixture(scope="module")
def detector():
    import os

    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    from deepspatial.model_store import open_detector

    return open_detector(Config().detector)


def _image(t_s, a: np.ndarray, encoding: str, truncate: bool = False):
    a = np.ascontiguousarray(a)
    data = a.view(np.uint8).reshape(-1)
    return T["sensor_msgs/msg/Image"](header=m.header(t_s, "camera"), height=a.shape[0], width=a.shape[1],
                                      encoding=encoding, is_bigendian=0, step=a.strides[0],
                                      data=data[: len(data) // 2] if truncate else data)


def _info(t_s, fx=K.fx):
    z = np.zeros
    return T["sensor_msgs/msg/CameraInfo"](
        header=m.header(t_s, "camera"), height=K.height, width=K.width, distortion_model="plumb_bob", d=z(5),
        k=np.array([fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1], float), r=z(9), p=z(12), binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def _bag(path):
    """2 s at 10 Hz; bad messages at known places; then 50 colour images with no depth at all."""
    rgb = np.full((K.height, K.width, 3), 90, np.uint8)
    dep = np.full((K.height, K.width), 3000, np.uint16)
    bad = {"odom": 0, "color": 0, "depth": 0, "info": 0}
    with Writer(path, version=9) as w:
        conns = {k: w.add_connection(TOPICS[k], TYPES[k], typestore=TYPESTORE) for k in TOPICS}

        def put(kind, t, msg=None, raw=None):
            w.write(conns[kind], int(round(t * 1e9)), raw if raw is not None else
                    TYPESTORE.serialize_cdr(msg, TYPES[kind]))

        for i in range(20):
            t = 1.0 + i * 0.1
            for j in range(5):                                   # odometry at 50 Hz, every 7th one NaN
                n = i * 5 + j
                x = math.nan if n % 7 == 3 else 0.01 * n
                bad["odom"] += n % 7 == 3
                put("odom", t + j * 0.02, m.odometry((t + j * 0.02, x, 0.0, 0.0, 0.1, 0.0)))
            if i == 4:
                put("info", t, _info(t, fx=0.0))                 # no focal length: skipped
                bad["info"] += 1
            put("info", t + 1e-6, _info(t))
            truncated, empty, garbage = i == 6, i == 9, i == 12
            put("color", t + 2e-6, _image(t, rgb, "rgb8", truncate=truncated))
            if empty:
                put("depth", t + 3e-6, _image(t, np.zeros((0, K.width), np.uint16), "16UC1"))
            elif garbage:
                put("depth", t + 3e-6, raw=b"\x00\x01\x00\x00not a CDR image")
            else:
                put("depth", t + 3e-6, _image(t, dep, "16UC1"))
            bad["color"] += truncated
            bad["depth"] += empty + garbage
        for i in range(50):                                      # the depth camera died: colour only
            t = 3.0 + i * 0.1
            put("odom", t, m.odometry((t, 0.2, 0.0, 0.0, 0.1, 0.0)))
            put("color", t + 2e-6, _image(t, rgb, "rgb8"))
    return bad


def test_what_replay_cannot_use_is_skipped_and_counted(tmp_path, detector, capsys):
    bag = tmp_path / "bad_bag"
    bad = _bag(bag)
    result = replay(bag, Config(), detector, tmp_path / "r.sqlite")
    for kind, n in bad.items():
        assert result.skipped.get(kind) == n, (kind, result.skipped)
    assert result.skipped["unpaired"] >= 50 - PAIR_WAIT, result.skipped
    assert result.frames >= 10, result
    summary = json.loads(result.summary_path.read_text())
    assert summary["skipped"] == result.skipped and "non-finite" in summary["skip_reasons"]["odom"], summary
    assert "truncated" in summary["skip_reasons"]["color"], summary["skip_reasons"]

    from deepspatial.cli import main

    assert main(["replay", str(bag), "--fast", "--db", str(tmp_path / "cli.sqlite")]) == 0
    out = capsys.readouterr()
    assert "skipped (could not use): " in out.out and "Traceback" not in out.err, out

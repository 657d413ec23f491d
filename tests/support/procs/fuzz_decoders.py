"""atheris (libFuzzer) harness over the message decoders: perception.codec and supervisor.ros.ros_io.

Run: ``python tests/support/procs/fuzz_decoders.py -runs=3000`` (libFuzzer flags). Any exception other than the
documented ValueError / MessageError is a crash: atheris prints it and exits non-zero.
"""
import json
import math
import os
import sys

import atheris
import numpy  # noqa: F401  (imported before instrumenting: only our modules get coverage probes)
import rclpy.qos  # noqa: F401
import perception.types  # noqa: F401

with atheris.instrument_imports():
    from perception import codec
    from supervisor.ros import ros_io

from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

DECODERS = (codec.decode_frame, codec.decode_token, codec.decode_track, codec.decode_forecast, codec.decode_robot)
ENCODINGS = ("rgb8", "bgr8", "16UC1", "mono16", "32FC1", "mono8", "")


def _json(data: bytes) -> None:
    if len(data) < 2:
        return
    text = data[1:].decode("utf-8", errors="replace")
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):  # not JSON: the node drops it before the codec
        return
    try:
        DECODERS[data[0] % len(DECODERS)](value)
    except ValueError:
        pass


def _image(fdp: atheris.FuzzedDataProvider) -> None:
    msg = Image(height=fdp.ConsumeIntInRange(0, 2**32 - 1) if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 8),
                width=fdp.ConsumeIntInRange(0, 2**32 - 1) if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 8),
                step=fdp.ConsumeIntInRange(0, 2**32 - 1) if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 40),
                encoding=ENCODINGS[fdp.ConsumeIntInRange(0, len(ENCODINGS) - 1)],
                is_bigendian=fdp.ConsumeIntInRange(0, 1))
    msg.data = fdp.ConsumeBytes(fdp.remaining_bytes())
    for decode in (ros_io.color_to_numpy, ros_io.depth_to_numpy):
        try:
            decode(msg)
        except ros_io.MessageError:
            pass


def _camera_info(fdp: atheris.FuzzedDataProvider) -> None:
    info = CameraInfo(width=fdp.ConsumeIntInRange(0, 2**32 - 1), height=fdp.ConsumeIntInRange(0, 2**32 - 1),
                      k=[fdp.ConsumeRegularFloat() if fdp.ConsumeBool() else fdp.ConsumeFloat() for _ in range(9)])
    try:
        fx, fy, cx, cy, w, h = ros_io.camera_info_to_k(info)
    except ros_io.MessageError:
        return
    if not (all(math.isfinite(v) for v in (fx, fy, cx, cy)) and fx >= ros_io.MIN_FOCAL_PX):
        raise AssertionError(f"accepted absurd intrinsics {fx, fy, cx, cy}")


def _odometry(fdp: atheris.FuzzedDataProvider) -> None:
    msg = Odometry()
    msg.header.stamp.sec = fdp.ConsumeIntInRange(-2**31, 2**31 - 1)
    msg.header.stamp.nanosec = fdp.ConsumeIntInRange(0, 2**32 - 1)
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    for obj, name in ((p, "x"), (p, "y"), (q, "x"), (q, "y"), (q, "z"), (q, "w"), (tw.linear, "x"),
                      (tw.angular, "z")):
        setattr(obj, name, fdp.ConsumeFloat())
    try:
        out = ros_io.odometry_to_tuple(msg)
    except ros_io.MessageError:
        return
    if not all(math.isfinite(v) for v in out):
        raise AssertionError(f"odometry decoded to a non-finite value {out}")


CANARY = bool(os.environ.get("DEEPSPATIAL_FUZZ_CANARY"))
TARGETS = (_json, _image, _camera_info, _odometry)


def one_input(data: bytes) -> None:
    """Byte 0 picks the target; the JSON target reads the rest as text (so a seed corpus of real messages
    starts it deep inside the codec), the message targets draw typed fields from it."""
    if not data:
        return
    if CANARY and data[0] % len(TARGETS) == 0:
        raise TypeError("canary: proves the harness reports an escaping exception")
    target = TARGETS[data[0] % len(TARGETS)]
    target(data[1:]) if target is _json else target(atheris.FuzzedDataProvider(data[1:]))


def seed_corpus() -> list[bytes]:
    """Valid messages of each kind (byte 0 = 0: the JSON target, byte 1: the decoder)."""
    from perception.types import Box, Forecast, Frame, Prediction, RobotState, Token, Track, TrackState

    tok = Token("person", 0.9, Box(10.0, 20.0, 5.0, 8.0), 10.0, (0.1, 0.2, 2.0), (2.0, -0.1, 0.8), 120, 40.0, 30)
    trk = Track(7, "person", True, True, TrackState.CONFIRMED, (1.0, 2.0), (0.5, 0.0), (0.0, 0.1),
                (0.1, 0.0, 0.0, 0.1), 5, 0, 2.0, 10.0, hist_peak=120, z_m=0.9)
    fc = Forecast(7, (Prediction(7, 1.0, (1.5, 2.0), 0.2, (0.3, 0.0), 2.3, False),), 1.0, 2.3, False, 0.5)
    rob = RobotState(0.0, 0.0, 0.1, 0.3, 0.0, 10.0)
    frame = codec.encode_frame(Frame(10.0, (tok,), (trk,), (fc,), rob, {"total": 3.0}), tokens=True)
    values = (frame, codec.encode(tok), codec.encode(trk), codec.encode(fc), codec.encode(rob))
    return [bytes([0, i]) + json.dumps(v).encode() for i, v in enumerate(values)] + [
        bytes([1]) + bytes(range(64)), bytes([2]) + bytes(range(128)), bytes([3]) + bytes(range(128))]


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--write-seeds":
        from pathlib import Path

        for i, seed in enumerate(seed_corpus()):
            (Path(sys.argv[2]) / f"seed{i}").write_bytes(seed)
        sys.exit(0)
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()

"""Bad input, fuzzed (issue 7): every message decoder and parser on malformed input raises only its
documented error (MessageError / ValueError / DetectorError) or returns a finite, well-formed value; the
gate's output never exceeds its input, component by component, and is zero for a non-finite command.

Hypothesis drives real rclpy message types, real JSON text, a real ONNX detector (a constant-output
model) and the real SupervisorService over a real SQLite log. The coverage-guided (atheris) run is in
tests/system/test_fuzz_atheris.py.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perception import codec
from perception.detector import Detector, DetectorError, Letterbox
from perception.egomotion import CameraExtrinsic
from perception.lexical import LexicalParams, token_from_detection, tokens_for_frame
from perception.types import (Box, Detection, Forecast, Frame, Intrinsics, Prediction, RobotState, Token, Track,
                              TrackState)
from supervisor.ros.frame_sync import FrameSync

pytest.importorskip("rclpy")
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

from supervisor.ros import ros_io  # noqa: E402

FUZZ = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NASTY = [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-300, 1e300, -1e300, 1.7976931348623157e308,
         -1.7976931348623157e308, math.nan, math.inf, -math.inf]
floats_any = st.one_of(st.sampled_from(NASTY), st.floats(allow_nan=True, allow_infinity=True),
                       st.floats(-1e4, 1e4))
UINT32 = 2**32 - 1
uint32 = st.one_of(st.integers(0, 16), st.sampled_from([0, 1, 2**16, 2**31 - 1, 2**31, UINT32]),
                   st.integers(0, UINT32))


# ---- sensor_msgs/Image ---------------------------------------------------------------------------------------

ENCODINGS = ["rgb8", "bgr8", "16UC1", "mono16", "32FC1", "mono8", "rgba8", "bgra8", "8UC3", "32FC3", "64FC1",
             "yuv422", "", "RGB8", "rgb8 ", "16uc1", "bayer_rggb8", "\x00", "ü"]
BYTES_PER_PIXEL = {"rgb8": 3, "bgr8": 3, "16UC1": 2, "mono16": 2, "32FC1": 4}


@st.composite
def images(draw):
    """Mostly malformed images, with some consistent ones (so the accept path is fuzzed too)."""
    enc = draw(st.one_of(st.sampled_from(ENCODINGS), st.text(max_size=12)))
    if draw(st.booleans()):  # consistent geometry, maybe padded, maybe truncated by a few bytes
        h, w = draw(st.integers(1, 6)), draw(st.integers(1, 6))
        step = w * BYTES_PER_PIXEL.get(enc, draw(st.integers(1, 4))) + draw(st.integers(0, 3))
        n = max(0, step * h - draw(st.sampled_from([0, 0, 0, 1, step])))
        data = draw(st.binary(min_size=n, max_size=n))
    else:
        h, w, step = draw(uint32), draw(uint32), draw(uint32)
        data = draw(st.binary(max_size=512))
    return Image(height=h, width=w, step=step, encoding=enc, is_bigendian=draw(st.integers(0, 1)), data=data)


@FUZZ
@given(images())
def test_colour_decoder_raises_only_message_error(msg):
    try:
        img = ros_io.color_to_numpy(msg)
    except ros_io.MessageError:
        return
    assert msg.encoding in ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
    assert img.shape == (msg.height, msg.width, 3) and img.dtype == np.uint8


@FUZZ
@given(images())
def test_depth_decoder_raises_only_message_error(msg):
    try:
        depth = ros_io.depth_to_numpy(msg)
    except ros_io.MessageError:
        return
    assert msg.encoding in ("16UC1", "mono16", "32FC1")
    assert depth.shape == (msg.height, msg.width)
    assert depth.dtype == (np.float32 if msg.encoding == "32FC1" else np.uint16)
    assert depth.dtype.isnative


# ---- sensor_msgs/CameraInfo ------------------------------------------------------------------------------------

@FUZZ
@given(st.lists(floats_any, min_size=9, max_size=9), uint32, uint32,
       st.lists(st.floats(1.0, 2000.0), min_size=2, max_size=2))
def test_camera_info_rejects_every_absurd_intrinsic(k, width, height, sane_f):
    if k[0] > 0 and k[4] > 0 and k[0] == k[0]:  # sometimes plausible focal lengths, so the accept path runs
        k[0], k[4] = sane_f
    info = CameraInfo(width=width, height=height, k=k)
    try:
        fx, fy, cx, cy, w, h = ros_io.camera_info_to_k(info)
    except ros_io.MessageError:
        return
    assert all(math.isfinite(v) for v in (fx, fy, cx, cy))
    assert ros_io.MIN_FOCAL_PX <= fx <= ros_io.MAX_FOCAL_PX and ros_io.MIN_FOCAL_PX <= fy <= ros_io.MAX_FOCAL_PX
    assert 0 <= cx <= w and 0 <= cy <= h and w > 0 and h > 0
    Intrinsics(fx, fy, cx, cy, w, h)  # what the perception node builds next: must not raise


def test_camera_info_focal_length_too_small_for_finite_deprojection():
    info = CameraInfo(width=8, height=8, k=[1e-300, 0, 4, 0, 1e-300, 4, 0, 0, 1])
    with pytest.raises(ros_io.MessageError, match="focal length"):
        ros_io.camera_info_to_k(info)


# ---- nav_msgs/Odometry and geometry_msgs/Twist -------------------------------------------------------------------

ODOM_FIELDS = ("pose.pose.position.x", "pose.pose.position.y", "pose.pose.position.z",
               "pose.pose.orientation.x", "pose.pose.orientation.y", "pose.pose.orientation.z",
               "pose.pose.orientation.w", "twist.twist.linear.x", "twist.twist.linear.y", "twist.twist.linear.z",
               "twist.twist.angular.x", "twist.twist.angular.y", "twist.twist.angular.z")
READ_FIELDS = {"pose.pose.position.x", "pose.pose.position.y", "pose.pose.orientation.x",
               "pose.pose.orientation.y", "pose.pose.orientation.z", "pose.pose.orientation.w",
               "twist.twist.linear.x", "twist.twist.angular.z"}


def _set(msg, dotted: str, value) -> None:
    *path, leaf = dotted.split(".")
    for p in path:
        msg = getattr(msg, p)
    setattr(msg, leaf, value)


@FUZZ
@given(st.fixed_dictionaries({f: floats_any for f in ODOM_FIELDS}),
       st.integers(-2**31, 2**31 - 1), st.integers(0, UINT32))
def test_odometry_decoder_rejects_every_non_finite_field(values, sec, nanosec):
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    for f, v in values.items():
        _set(msg, f, v)
    try:
        out = ros_io.odometry_to_tuple(msg)
    except ros_io.MessageError as err:   # the serialized form (the perception node's raw read) refuses it too
        with pytest.raises(ros_io.MessageError, match=str(err)):
            ros_io.odometry_from_cdr(serialize_message(msg))
        return
    assert ros_io.odometry_from_cdr(serialize_message(msg))[0] == out
    assert all(math.isfinite(values[f]) for f in READ_FIELDS), "a non-finite field was accepted"
    assert len(out) == 6 and all(math.isfinite(v) for v in out)
    assert -math.pi <= out[3] <= math.pi


@pytest.mark.parametrize("field", sorted(READ_FIELDS))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_odometry_each_field_non_finite_is_rejected(field, bad):
    msg = Odometry()
    msg.pose.pose.orientation.w = 1.0
    ros_io.odometry_to_tuple(msg)  # the clean message passes
    _set(msg, field, bad)
    with pytest.raises(ros_io.MessageError, match="non-finite"):
        ros_io.odometry_to_tuple(msg)


@FUZZ
@given(st.binary(max_size=64), st.integers(0, 800), st.integers(0, 800), st.booleans())
def test_serialized_odometry_of_any_bytes_raises_only_message_error(noise, at, cut, big_endian):
    """Bytes as a raw subscription could hand them over: a real message overwritten, cut or re-flagged."""
    msg = Odometry()
    msg.child_frame_id, msg.pose.pose.orientation.w = "base_link", 1.0
    data = bytearray(serialize_message(msg))
    data[at:at + len(noise)] = noise
    data = data[:cut] if cut < len(data) else data
    if big_endian and len(data) > 1:
        data[1] = 0
    try:
        out, child = ros_io.odometry_from_cdr(bytes(data))
    except ros_io.MessageError:
        return
    assert len(out) == 6 and all(math.isfinite(v) for v in out) and isinstance(child, str)


def test_odometry_zero_quaternion_is_rejected():
    msg = Odometry()
    msg.pose.pose.orientation.w = 0.0  # ROS' default quaternion is the identity; zero is no rotation at all
    with pytest.raises(ros_io.MessageError, match="zero quaternion"):
        ros_io.odometry_to_tuple(msg)


# ---- the command path: Twist -> Command -> SupervisorService.on_command -----------------------------------------

class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    from supervisor.build import build_service
    from supervisor.config import Config
    from supervisor.events.writer import EventWriter

    clock = _Clock()
    svc = build_service(Config(), clock=clock,
                            events=EventWriter(tmp_path_factory.mktemp("fuzz") / "events.sqlite", clock=clock))
    svc.start()
    svc.fuzz_clock = clock
    yield svc
    svc.close()


def _assert_within_input(cmd_in, cmd_out) -> None:
    a, b = cmd_in.as_tuple(), cmd_out.as_tuple()
    if not all(math.isfinite(v) for v in a):
        assert b == (0.0,) * 6, f"non-finite input {a} gave {b}"
        return
    for v_in, v_out in zip(a, b):
        assert math.isfinite(v_out)
        assert abs(v_out) <= abs(v_in), f"output {b} exceeds input {a}"
        assert v_out == 0.0 or (v_out > 0) == (v_in > 0), f"output {b} flips the sign of {a}"


finite_moderate = st.floats(-50.0, 50.0)
vec2 = st.tuples(floats_any, floats_any)
vec2_ok = st.tuples(finite_moderate, finite_moderate)


@st.composite
def tracks_and_forecasts(draw):
    n = draw(st.integers(0, 6))
    tracks, forecasts = [], []
    for i in range(n):
        v = vec2 if draw(st.integers(0, 5)) == 0 else vec2_ok  # mostly plausible, sometimes NaN / huge
        tracks.append(Track(id=i, class_name=draw(st.sampled_from(["person", "dog", "chair", "car", ""])),
                            dynamic=draw(st.booleans()), alive=draw(st.booleans()),
                            state=draw(st.sampled_from(list(TrackState))), position=draw(v), velocity=draw(v),
                            accel=draw(v), covariance=(0.1, 0.0, 0.0, 0.1), hits=draw(st.integers(0, 100)),
                            misses=draw(st.integers(0, 10)), age_s=draw(st.floats(0, 100)), last_stamp_s=0.0))
        if draw(st.booleans()):
            d = draw(st.one_of(finite_moderate, floats_any))
            preds = tuple(Prediction(i, h, draw(v), 0.1, (0.0, 0.0), draw(st.one_of(finite_moderate, floats_any)),
                                     draw(st.booleans())) for h in (1.0, 3.0, 5.0))
            forecasts.append(Forecast(i, preds, draw(st.floats(0, 5)), d, draw(st.booleans()), 0.5))
    return tracks, forecasts


commands = st.tuples(*[st.one_of(floats_any, st.floats(-2.0, 2.0))] * 6)


@FUZZ
@given(st.lists(st.tuples(tracks_and_forecasts(), commands, st.floats(0.0, 1.0)), min_size=1, max_size=8))
def test_on_command_output_stays_within_the_input_per_component(service, steps):
    from supervisor.gate import Command

    clock = service.fuzz_clock
    for (tracks, forecasts), values, dt in steps:
        clock.t += dt  # up to 1 s between steps: some inputs go stale, the watchdog faults
        robot = RobotState(0.0, 0.0, 0.0, 0.3, 0.0, clock.t)
        service.on_odom(robot)
        service.on_frame(tracks, forecasts, robot, clock.t)
        cmd = Command.from_tuple(values)
        _assert_within_input(cmd, service.on_command(cmd, clock.t))
        tick = service.tick()
        assert tick is None or tick.as_tuple() == (0.0,) * 6


@FUZZ
@given(commands)
def test_twist_message_through_the_gate(service, values):
    from supervisor.gate import Command

    msg = Twist()
    ros_io.tuple_to_twist(values, msg)
    cmd = Command.from_tuple(ros_io.twist_to_tuple(msg))
    clock = service.fuzz_clock
    clock.t += 0.05
    robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0, clock.t)
    service.on_odom(robot)
    service.on_frame([], [], robot, clock.t)
    _assert_within_input(cmd, service.on_command(cmd, clock.t))


# ---- tracks JSON (perception.codec) -----------------------------------------------------------------------------

json_leaf = st.one_of(st.none(), st.booleans(), st.integers(), st.sampled_from([10**400, -10**400, 2**63]),
                      floats_any, st.text(max_size=8), st.sampled_from(["nan", "inf", "-inf", "1e999", "3"]))
json_any = st.recursive(json_leaf, lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                          st.dictionaries(st.text(max_size=12), kids, max_size=5)),
                        max_leaves=20)

_TRACK = Track(7, "person", True, True, TrackState.CONFIRMED, (1.0, 2.0), (0.5, 0.0), (0.0, 0.1),
               (0.1, 0.0, 0.0, 0.1), 5, 0, 2.0, 10.0, hist_peak=120, z_m=0.9)
_TOKEN = Token("person", 0.9, Box(10.0, 20.0, 5.0, 8.0), 10.0, (0.1, 0.2, 2.0), (2.0, -0.1, 0.8), 120, 40.0, 30)
_FORECAST = Forecast(7, (Prediction(7, 1.0, (1.5, 2.0), 0.2, (0.3, 0.0), 2.3, False),), 1.0, 2.3, False, 0.5)
_ROBOT = RobotState(0.0, 0.0, 0.1, 0.3, 0.0, 10.0)
VALID = {
    "token": (codec.decode_token, codec.encode(_TOKEN)),
    "track": (codec.decode_track, codec.encode(_TRACK)),
    "forecast": (codec.decode_forecast, codec.encode(_FORECAST)),
    "robot": (codec.decode_robot, codec.encode(_ROBOT)),
    "frame": (codec.decode_frame, codec.encode_frame(Frame(10.0, (_TOKEN,), (_TRACK,), (_FORECAST,), _ROBOT,
                                                           {"total": 3.0}), tokens=True)),
}


def _paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, prefix + (i,))


def _mutate(value, path, new, delete):
    if not path:
        return new
    out = json.loads(json.dumps(value))
    node = out
    for p in path[:-1]:
        node = node[p]
    if delete and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = new
    return out


def _all_finite(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, (list, tuple)):
        return all(_all_finite(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return all(_all_finite(getattr(value, f)) for f in value.__dataclass_fields__)
    if isinstance(value, dict):
        return all(_all_finite(v) for v in value.values())
    return True


def _decode_or_value_error(decode, data):
    try:
        out = decode(data)
    except ValueError:
        return None
    assert _all_finite(out), f"decoded a non-finite value from {data!r:.300}"
    return out


@FUZZ
@given(st.sampled_from(sorted(VALID)), json_any)
def test_codec_decoders_on_arbitrary_json_raise_only_value_error(kind, data):
    _decode_or_value_error(VALID[kind][0], data)


@FUZZ
@given(st.sampled_from(sorted(VALID)), st.data(), json_any, st.booleans())
def test_codec_decoders_on_one_mutated_field_raise_only_value_error(kind, data, new, delete):
    decode, valid = VALID[kind]
    path = data.draw(st.sampled_from(list(_paths(valid))))
    _decode_or_value_error(decode, _mutate(valid, path, new, delete))


@FUZZ
@given(st.sampled_from(sorted(VALID)), st.data(), json_any, st.booleans())
def test_tracks_topic_text_as_the_node_reads_it(kind, data, new, delete):
    """JSON text (NaN and 1e999 allowed by Python's parser) -> json.loads -> decode_frame, as the supervisor
    node's tracks callback does."""
    _, valid = VALID["frame"]
    path = data.draw(st.sampled_from(list(_paths(valid))))
    text = json.dumps(_mutate(valid, path, new, delete))
    _decode_or_value_error(codec.decode_frame, json.loads(text))


def test_valid_messages_round_trip():
    for kind, (decode, valid) in VALID.items():
        assert _decode_or_value_error(decode, valid) is not None, kind


@pytest.mark.parametrize("key", ["tokens", "tracks", "forecasts"])
def test_enormous_lists_are_refused_before_decoding(key):
    _, valid = VALID["frame"]
    big = {**valid, key: [valid[key][0]] * (codec.MAX_ITEMS + 1)}
    with pytest.raises(ValueError, match="more than"):
        codec.decode_frame(big)
    ok = {**valid, key: [valid[key][0]] * 2000}  # a large but legal frame decodes whole
    assert len(getattr(codec.decode_frame(ok), key)) == 2000
    fc = {**codec.encode(_FORECAST), "predictions": [codec.encode(_FORECAST)["predictions"][0]] * 10**5}
    with pytest.raises(ValueError, match="more than"):
        codec.decode_forecast(fc)


@pytest.mark.parametrize("raw", ['{"stamp_s": 1e999}', '{"stamp_s": NaN}', '{"stamp_s": 1, "robot": {"x": 1}}', '[]',
                                 '"frame"', 'null',
                                 '{"stamp_s": 1, "tokens": [{"class_name": "a", "score": 1, "stamp_s": 1,'
                                 ' "box": {"cx": 1, "cy": 1, "w": 1, "h": 1}, "hist_peak": Infinity}]}',
                                 '{"stamp_s": ' + "9" * 400 + '}'])
def test_known_bad_frames_are_value_errors(raw):
    with pytest.raises(ValueError):
        codec.decode_frame(json.loads(raw))


# ---- detector postprocess (a real ONNX session, constant-output model) --------------------------------------------

HW = (64, 64)
CELLS = 64 // 8 * 64 // 8 + 64 // 16 * 64 // 16 + 64 // 32 * 64 // 32  # 84 anchor-free cells at 64x64


@pytest.fixture(scope="module")
def detectors(tmp_path_factory):
    from tests.support.onnx_fixtures import constant_output_model

    d = tmp_path_factory.mktemp("det")
    yolox = Detector(constant_output_model(d / "yolox.onnx", np.zeros((1, CELLS, 85), np.float32), HW),
                     input_size=64, layout="yolox")
    v5 = Detector(constant_output_model(d / "v5.onnx", np.zeros((1, 3 * CELLS, 85), np.float32), HW),
                  input_size=64, layout="yolov5")
    v8 = Detector(constant_output_model(d / "v8.onnx", np.zeros((1, 84, CELLS), np.float32), HW),
                  input_size=64, layout="yolov8")
    return {"yolox": yolox, "yolov5": v5, "yolov8": v8}


raw_values = st.one_of(st.sampled_from([0.0, 0.5, 0.99, 1.0, 2.0, -1.0, 1e30, -1e30, 3e38, math.nan, math.inf,
                                        -math.inf]), st.floats(-10, 100, width=32))


def _check_detections(dets, lb: Letterbox):
    for d in dets:
        assert isinstance(d, Detection)
        assert all(math.isfinite(v) for v in (d.box.cx, d.box.cy, d.box.w, d.box.h, d.score)), d
        x1, y1, x2, y2 = d.box.corners
        assert -1e-6 <= x1 < x2 <= lb.image_w + 1e-6 and -1e-6 <= y1 < y2 <= lb.image_h + 1e-6, d


@FUZZ
@given(st.sampled_from(["yolox", "yolov5", "yolov8"]), st.data(), raw_values)
def test_postprocess_of_wild_raw_outputs(detectors, layout, data, fill):
    det = detectors[layout]
    shape = {"yolox": (1, CELLS, 85), "yolov5": (1, data.draw(st.integers(0, 400)), 85),
             "yolov8": (1, 84, CELLS)}[layout]
    out = np.full(shape, fill, dtype=np.float32)
    n = data.draw(st.integers(0, 40))
    flat = out.reshape(-1)
    if flat.size:
        for idx, v in zip(data.draw(st.lists(st.integers(0, flat.size - 1), min_size=n, max_size=n)),
                          data.draw(st.lists(raw_values, min_size=n, max_size=n))):
            flat[idx] = v
    lb = Letterbox(data.draw(st.sampled_from([0.1, 1.0, 0.5])), 0.0, 0.0, 640, 480)
    try:
        dets = det.postprocess(out, lb)
    except DetectorError:
        return
    _check_detections(dets, lb)


@pytest.mark.parametrize("n", [0, 1, 200_000])
@pytest.mark.parametrize("fill", [0.9, math.nan])
def test_postprocess_empty_and_enormous_outputs(detectors, n, fill):
    rng = np.random.default_rng(n)
    out = np.full((1, n, 85), fill, np.float32)
    if n and fill == 0.9:
        out[0, :, 0:2] = rng.uniform(0, 64, (n, 2))
        out[0, :, 2:4] = rng.uniform(1, 20, (n, 2))
    lb = Letterbox(0.1, 0.0, 0.0, 640, 480)
    dets = detectors["yolov5"].postprocess(out, lb)
    _check_detections(dets, lb)
    assert len(dets) <= 300


# ---- lexical --------------------------------------------------------------------------------------------------

boxes = st.builds(Box, floats_any, floats_any, floats_any, floats_any) | st.builds(
    Box, st.floats(-20, 40), st.floats(-20, 40), st.floats(-5, 60), st.floats(-5, 60))


@st.composite
def intrinsics(draw):
    vals = [draw(st.one_of(floats_any, st.floats(0.5, 100.0))) for _ in range(4)]
    return Intrinsics(*vals, draw(st.sampled_from([0, 16])), draw(st.sampled_from([0, 12])))


@st.composite
def depth_images(draw):
    if draw(st.booleans()):
        return np.array(draw(st.lists(st.integers(0, 65535), min_size=192, max_size=192)), np.uint16).reshape(12, 16)
    kind = draw(st.sampled_from(["image", "cloud"]))
    n = 192 * (3 if kind == "cloud" else 1)
    vals = np.array(draw(st.lists(st.one_of(floats_any, st.floats(0, 8)), min_size=n, max_size=n)), np.float64)
    return vals.astype(np.float32).reshape((12, 16, 3) if kind == "cloud" else (12, 16))


@FUZZ
@given(st.lists(boxes, min_size=0, max_size=5), st.data(), depth_images(), st.booleans(),
       st.sampled_from(["median", "mean"]))
def test_lexical_with_absurd_boxes_and_intrinsics(box_list, data, depth, with_colour, estimator):
    try:
        k = data.draw(intrinsics())
    except ValueError:  # Intrinsics refuses NaN / inf / non-positive focal lengths itself
        return
    colour = np.full((12, 16, 3), 128, np.uint8) if with_colour else None
    dets = [Detection(b, "person", 0.9) for b in box_list]
    params = LexicalParams(estimator=estimator, min_range_m=0.0, max_range_m=100.0)
    pose = RobotState(1.0, 2.0, 0.5)
    for det in dets:
        try:
            tok = token_from_detection(det, depth, k, 1.0, colour, params)
        except ValueError:
            continue
        assert tok.position_cam is None or all(math.isfinite(c) for c in tok.position_cam), tok
    try:
        toks = tokens_for_frame(dets, depth, k, 1.0, colour, params, pose=pose, extrinsic=CameraExtrinsic(),
                                skip_invalid=True)
    except ValueError:
        return
    for tok in toks:
        assert tok.position is None or all(math.isfinite(c) for c in tok.position), tok


# ---- frame sync ------------------------------------------------------------------------------------------------

@FUZZ
@given(st.lists(st.tuples(st.booleans(), st.one_of(floats_any, st.floats(0, 10))), max_size=60),
       st.floats(0.0, 0.1), st.integers(1, 6))
def test_frame_sync_with_wild_stamps(pushes, slop_s, queue_size):
    sync = FrameSync(slop_s, queue_size)
    for is_colour, stamp in pushes:
        pair = (sync.push_color if is_colour else sync.push_depth)(stamp, stamp)
        assert len(sync._color) <= queue_size and len(sync._depth) <= queue_size
        if pair is not None:
            assert abs(pair.color - pair.depth) <= slop_s and pair.stamp_s == pair.color
        assert sync.dropped >= 0

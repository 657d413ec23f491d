"""Message conversions at the ROS edge: round trips, and a clear MessageError for every malformed field."""
import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

from supervisor.ros import ros_io  # noqa: E402


def test_colour_round_trip_and_bgr_swap():
    rgb = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    msg = Image()
    ros_io.numpy_to_image(rgb, "rgb8", msg)
    assert np.array_equal(ros_io.color_to_numpy(msg), rgb)
    ros_io.numpy_to_image(rgb[:, :, ::-1], "bgr8", msg)
    assert np.array_equal(ros_io.color_to_numpy(msg), rgb)


@pytest.mark.parametrize("array, enc", [(np.arange(12, dtype=np.uint16).reshape(3, 4), "16UC1"),
                                        (np.linspace(0, 5, 12, dtype=np.float32).reshape(3, 4), "32FC1")])
def test_depth_round_trip(array, enc):
    msg = Image()
    ros_io.numpy_to_image(array, enc, msg)
    assert np.array_equal(ros_io.depth_to_numpy(msg), array)


@pytest.mark.parametrize("encoding, channels", [("rgb8", 3), ("bgr8", 3), ("rgba8", 4), ("bgra8", 4), ("mono8", 1)])
def test_every_accepted_colour_encoding_decodes_to_rgb(encoding, channels):
    rgb = np.array([[[10, 20, 30], [40, 50, 60]]], dtype=np.uint8)
    src = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1], "rgba8": np.dstack([rgb, np.full((1, 2), 255, np.uint8)]),
           "bgra8": np.dstack([rgb[:, :, ::-1], np.full((1, 2), 255, np.uint8)]), "mono8": rgb[:, :, :1]}[encoding]
    msg = Image()
    ros_io.numpy_to_image(np.ascontiguousarray(src), encoding, msg)
    out = ros_io.color_to_numpy(msg)
    assert out.shape == (1, 2, 3) and out.dtype == np.uint8
    expected = np.repeat(rgb[:, :, :1], 3, axis=2) if encoding == "mono8" else rgb
    assert np.array_equal(out, expected)


def test_depth_unit_reaches_lexical_params():
    from supervisor.config import Config, merge
    from supervisor.perception_factory import lexical_params
    assert lexical_params(Config()).depth_unit_m == 0.001
    assert lexical_params(merge(Config(), {"camera": {"depth_unit_m": 0.0001}})).depth_unit_m == 0.0001


def test_padded_rows_are_honoured():
    msg = Image(height=2, width=2, encoding="16UC1", step=6, data=bytes([1, 0, 2, 0, 99, 99, 3, 0, 4, 0, 99, 99]))
    assert ros_io.depth_to_numpy(msg).tolist() == [[1, 2], [3, 4]]


@pytest.mark.parametrize("msg, match", [
    (Image(height=2, width=2, encoding="yuv422", step=4, data=bytes(8)), "unsupported colour encoding 'yuv422'"),
    (Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(7)), "truncated"),
    (Image(height=2, width=2, encoding="rgb8", step=3, data=bytes(12)), "step"),
    (Image(height=0, width=2, encoding="rgb8", step=6, data=bytes()), "no pixels"),
])
def test_malformed_images_raise_message_error(msg, match):
    with pytest.raises(ros_io.MessageError, match=match):
        (ros_io.depth_to_numpy if msg.encoding.endswith("C1") else ros_io.color_to_numpy)(msg)


def test_camera_info_validation():
    info = CameraInfo(width=640, height=480, k=[600.0, 0, 320, 0, 600.0, 240, 0, 0, 1])
    assert ros_io.camera_info_to_k(info) == (600.0, 600.0, 320.0, 240.0, 640, 480)
    info.k = [0.0, 0, 320, 0, 600.0, 240, 0, 0, 1]
    with pytest.raises(ros_io.MessageError):
        ros_io.camera_info_to_k(info)
    info.k = [600.0, 0, 5000, 0, 600.0, 240, 0, 0, 1]
    with pytest.raises(ros_io.MessageError):
        ros_io.camera_info_to_k(info)


def test_odometry_and_twist():
    odom = Odometry()
    odom.header.stamp.sec, odom.header.stamp.nanosec = 3, 500_000_000
    odom.pose.pose.position.x = 1.0
    odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(0.25), math.cos(0.25)
    odom.twist.twist.linear.x, odom.twist.twist.angular.z = 0.4, 0.1
    t, x, y, yaw, v, w = ros_io.odometry_to_tuple(odom)
    assert (t, x, y, v, w) == (3.5, 1.0, 0.0, 0.4, 0.1) and math.isclose(yaw, 0.5)
    odom.twist.twist.linear.x = float("nan")
    with pytest.raises(ros_io.MessageError):
        ros_io.odometry_to_tuple(odom)
    tw = Twist()
    ros_io.tuple_to_twist((1, 2, 3, 4, 5, 6), tw)
    assert ros_io.twist_to_tuple(tw) == (1, 2, 3, 4, 5, 6)


def test_stamp_conversion():
    from builtin_interfaces.msg import Time

    t = Time()
    ros_io.s_to_stamp(12.999999999, t)
    assert t.sec in (12, 13) and 0 <= t.nanosec <= 999_999_999
    ros_io.s_to_stamp(7.25, t)
    assert ros_io.stamp_to_s(t) == 7.25


@pytest.mark.parametrize("array, enc, frame_id", [
    (np.random.default_rng(1).integers(0, 255, (5, 7, 3), dtype=np.uint8), "rgb8", "camera_color_optical_frame"),
    (np.random.default_rng(2).integers(0, 255, (3, 5, 4), dtype=np.uint8), "bgra8", ""),
    (np.arange(35, dtype=np.uint16).reshape(5, 7), "16UC1", "a"),
    (np.linspace(0, 5, 12, dtype=np.float32).reshape(3, 4), "32FC1", "abc")])
def test_a_serialized_image_read_in_place_decodes_as_the_message_does(array, enc, frame_id):
    """raw=True subscriptions: the CDR read straight into numpy gives the same stamp, frame and pixels."""
    from rclpy.serialization import serialize_message

    msg = Image()
    ros_io.numpy_to_image(array, enc, msg)
    msg.header.frame_id = frame_id
    ros_io.s_to_stamp(1234.5678, msg.header.stamp)
    raw = ros_io.image_from_cdr(serialize_message(msg))
    assert (raw.frame_id, raw.height, raw.width, raw.encoding, raw.step) == \
        (frame_id, msg.height, msg.width, enc, msg.step)
    assert raw.stamp_s == pytest.approx(1234.5678, abs=1e-9)
    decode = ros_io.color_to_numpy if enc in ("rgb8", "bgra8") else ros_io.depth_to_numpy
    assert np.array_equal(decode(raw), decode(msg))


def test_a_truncated_or_foreign_serialized_image_is_a_message_error_and_bad_pixels_are_still_refused():
    from rclpy.serialization import serialize_message

    msg = Image()
    ros_io.numpy_to_image(np.zeros((4, 6, 3), np.uint8), "rgb8", msg)
    msg.header.frame_id = "cam"
    data = serialize_message(msg)
    for cut in (0, 3, 9, 20, 40, len(data) - 1):
        with pytest.raises(ros_io.MessageError):
            ros_io.image_from_cdr(data[:cut])
    with pytest.raises(ros_io.MessageError, match="not CDR"):
        ros_io.image_from_cdr(b"\x07\x07" + data[2:])
    msg.encoding = "yuv422"
    with pytest.raises(ros_io.MessageError, match="unsupported colour encoding"):
        ros_io.color_to_numpy(ros_io.image_from_cdr(serialize_message(msg)))
    msg.encoding, msg.data = "rgb8", bytes(10)
    with pytest.raises(ros_io.MessageError, match="image data truncated"):
        ros_io.color_to_numpy(ros_io.image_from_cdr(serialize_message(msg)))


@pytest.mark.parametrize("child", ["base_link", "", "a_rather_long_child_frame_id"])
def test_serialized_odometry_reads_as_the_message_does_and_bad_fields_are_refused(child):
    """raw=True odometry: the CDR read in place gives what odometry_to_tuple gives the message, for any
    string lengths (the doubles' alignment depends on them), and the same refusals."""
    from rclpy.serialization import serialize_message

    odom = Odometry()
    odom.header.stamp.sec, odom.header.stamp.nanosec = 1734567890, 250_000_000
    odom.header.frame_id, odom.child_frame_id = "odom", child
    odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = 1.5, -2.25, 9.0
    odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(0.4), math.cos(0.4)
    odom.pose.covariance = [float(i) for i in range(36)]
    odom.twist.twist.linear.x, odom.twist.twist.linear.y, odom.twist.twist.angular.z = 0.6, 7.0, -0.3
    odom.twist.covariance = [-float(i) for i in range(36)]
    values, child_frame_id = ros_io.odometry_from_cdr(serialize_message(odom))
    assert values == ros_io.odometry_to_tuple(odom) and child_frame_id == child
    assert values[1:3] == (1.5, -2.25) and (values[4], values[5]) == (0.6, -0.3) and math.isclose(values[3], 0.8)
    data = serialize_message(odom)
    for cut in (0, 3, 11, 30, len(data) - 1):
        with pytest.raises(ros_io.MessageError, match="odometry"):
            ros_io.odometry_from_cdr(data[:cut])
    odom.twist.twist.angular.z = float("inf")
    with pytest.raises(ros_io.MessageError, match="non-finite"):
        ros_io.odometry_from_cdr(serialize_message(odom))
    odom.twist.twist.angular.z, odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = 0.0, 0.0, 0.0
    with pytest.raises(ros_io.MessageError, match="zero quaternion"):
        ros_io.odometry_from_cdr(serialize_message(odom))


@pytest.mark.parametrize("text", ["", "a", "abcd", '{"stamp_s": 1.5, "tracks": []}', "héllo ✓"])
def test_a_string_message_serialized_by_hand_is_what_rclpy_writes_and_reads(text):
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import String

    raw = ros_io.string_message(text)
    assert raw == serialize_message(String(data=text))
    assert deserialize_message(raw, String).data == text

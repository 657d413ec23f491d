"""Message <-> numpy/dataclass conversions and QoS profiles for the rclpy edge.

There is no cv_bridge or tf2 on the PyPI Jazzy wheels, so the few conversions the nodes need live here.
Every decoder validates what it reads and raises ``MessageError`` with the reason: a callback turns that
into a dropped frame plus a diagnostic, never a crash.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Optional

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

SENSOR_QOS = qos_profile_sensor_data
COMMAND_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
STATE_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
DATA_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)

_COLOR = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}   # channels
#: Plausible focal lengths (pixels): a 0.1 mm pinhole to a long telephoto on a large sensor.
MIN_FOCAL_PX, MAX_FOCAL_PX = 1.0, 1.0e6
_DEPTH = {"16UC1": np.dtype("<u2"), "mono16": np.dtype("<u2"), "32FC1": np.dtype("<f4")}


class MessageError(ValueError):
    """A message could not be used; the text says why (shown in diagnostics, rate-limited in the log)."""


def stamp_to_s(stamp) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def s_to_stamp(t_s: float, stamp) -> None:
    """Fill a builtin_interfaces/Time in place from seconds."""
    sec = math.floor(t_s)
    stamp.sec = int(sec)
    stamp.nanosec = min(int(round((t_s - sec) * 1e9)), 999_999_999)


@dataclass(frozen=True)
class RawImage:
    """The fields of a sensor_msgs/Image read straight from its serialized form (``image_from_cdr``): what
    ``color_to_numpy`` and ``depth_to_numpy`` take, like the message itself; ``data`` a view of the buffer."""

    stamp_s: float
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


def image_from_cdr(buf: bytes) -> RawImage:
    """A serialized sensor_msgs/Image (what a ``raw=True`` subscription hands over) -> its fields, without
    building the Python message (which copies the pixels into an array.array): the pixels stay in ``buf``.

    The layout is CDR (XCDR1): a 4-byte encapsulation header (byte 1: 1 little-endian, 0 big-endian), then
    header.stamp (int32 sec, uint32 nanosec), header.frame_id (uint32 length with the NUL, bytes), height,
    width (uint32), encoding (string), is_bigendian (uint8), step (uint32), data (uint32 length, bytes);
    every uint32 is aligned to 4 bytes from the end of the encapsulation header. A message that ends early
    or is not CDR is a MessageError."""
    view = memoryview(buf)
    if len(view) < 4 or view[0] != 0 or view[1] not in (0, 1):
        raise MessageError("image message is not CDR (bad encapsulation header)")
    order = "<" if view[1] == 1 else ">"
    u32 = struct.Struct(order + "I")
    pos = 4

    def uint32() -> int:
        nonlocal pos
        pos += -(pos - 4) % 4
        if pos + 4 > len(view):
            raise MessageError(f"image message truncated at byte {pos} of {len(view)}")
        value = u32.unpack_from(view, pos)[0]
        pos += 4
        return value

    def string() -> str:
        nonlocal pos
        n = uint32()
        if n == 0 or pos + n > len(view):
            raise MessageError(f"image message truncated or malformed: a string of {n} bytes at byte {pos}")
        text = bytes(view[pos:pos + n - 1]).decode("utf-8", "replace")
        pos += n
        return text

    sec = uint32()
    sec = sec - (1 << 32) if sec >= 1 << 31 else sec          # int32
    nanosec = uint32()
    frame_id = string()
    height, width = uint32(), uint32()
    encoding = string()
    if pos >= len(view):
        raise MessageError(f"image message truncated at byte {pos} of {len(view)}")
    is_bigendian = view[pos]
    pos += 1
    step = uint32()
    n = uint32()
    if pos + n > len(view):
        raise MessageError(f"image data truncated: {len(view) - pos} bytes in the message, it says {n}")
    return RawImage(float(sec) + float(nanosec) * 1e-9, frame_id, height, width, encoding, is_bigendian, step,
                    view[pos:pos + n])


def _check_size(msg, channels: int, itemsize: int) -> None:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise MessageError(f"image has no pixels ({w}x{h})")
    if h * w > 40_000_000:
        raise MessageError(f"image too large ({w}x{h})")
    if step < w * channels * itemsize:
        raise MessageError(f"step {step} shorter than a row ({w}x{channels}x{itemsize} bytes)")
    if len(msg.data) < step * h:
        raise MessageError(f"image data truncated: {len(msg.data)} bytes, expected {step * h}")


def color_to_numpy(msg) -> np.ndarray:
    """sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8) -> HxWx3 uint8 in RGB order (alpha dropped, grey
    repeated in the three channels)."""
    channels = _COLOR.get(msg.encoding)
    if channels is None:
        raise MessageError(f"unsupported colour encoding {msg.encoding!r} ({', '.join(_COLOR)})")
    _check_size(msg, channels, 1)
    buf = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height)
    img = buf.reshape(msg.height, msg.step)[:, : msg.width * channels].reshape(msg.height, msg.width, channels)
    if channels == 1:
        return np.repeat(img, 3, axis=2)
    img = img[:, :, :3]
    return img[:, :, ::-1] if msg.encoding.startswith("bgr") else img


def depth_to_numpy(msg) -> np.ndarray:
    """sensor_msgs/Image (16UC1/mono16 counts of ``camera.depth_unit_m``, or 32FC1 metres) -> HxW uint16 or
    float32, as sent."""
    dtype = _DEPTH.get(msg.encoding)
    if dtype is None:
        raise MessageError(f"unsupported depth encoding {msg.encoding!r} ({', '.join(_DEPTH)})")
    _check_size(msg, 1, dtype.itemsize)
    if msg.is_bigendian:
        dtype = dtype.newbyteorder(">")
    elif msg.step == msg.width * dtype.itemsize:   # the usual case: read in place, no copy
        return np.frombuffer(msg.data, dtype=dtype, count=msg.height * msg.width).reshape(msg.height, msg.width)
    raw = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height).reshape(msg.height, msg.step)
    return raw[:, : msg.width * dtype.itemsize].copy().view(dtype).reshape(msg.height, msg.width).astype(dtype.newbyteorder("="))


def numpy_to_image(array: np.ndarray, encoding: str, msg) -> None:
    """Fill a sensor_msgs/Image in place (for the simulator and tests)."""
    a = np.ascontiguousarray(array)
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(a.strides[0])
    msg.data = a.tobytes()


def camera_info_to_k(msg) -> tuple[float, float, float, float, int, int]:
    """sensor_msgs/CameraInfo -> (fx, fy, cx, cy, width, height), validated."""
    k = [float(v) for v in msg.k]
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    w, h = int(msg.width), int(msg.height)
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise MessageError(f"camera info has invalid intrinsics fx={fx} fy={fy} cx={cx} cy={cy}")
    # a focal length of 1e-300 px is finite but deprojects every pixel to infinity: bound it to real optics
    if not (MIN_FOCAL_PX <= fx <= MAX_FOCAL_PX and MIN_FOCAL_PX <= fy <= MAX_FOCAL_PX):
        raise MessageError(f"camera info focal length fx={fx} fy={fy} outside [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:g}] px")
    if w <= 0 or h <= 0 or not (0 <= cx <= w and 0 <= cy <= h):
        raise MessageError(f"camera info principal point ({cx}, {cy}) outside a {w}x{h} image")
    return fx, fy, cx, cy, w, h


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def odometry_to_tuple(msg) -> tuple[float, float, float, float, float, float]:
    """nav_msgs/Odometry -> (stamp_s, x, y, yaw, v_mps, w_radps); planar, validated finite."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    tw = msg.twist.twist
    quat = (q.x, q.y, q.z, q.w)
    # every field read must be finite: atan2 can turn an infinite quaternion component into a finite yaw
    if not all(math.isfinite(v) for v in (p.x, p.y, tw.linear.x, tw.angular.z, *quat)):
        raise MessageError("odometry has a non-finite field")
    if math.fsum(c * c for c in quat) < 1e-12:
        raise MessageError("odometry orientation is a zero quaternion")
    values = (stamp_to_s(msg.header.stamp), p.x, p.y, yaw_from_quaternion(*quat), tw.linear.x, tw.angular.z)
    if not all(math.isfinite(v) for v in values):
        raise MessageError("odometry has a non-finite field")
    return tuple(float(v) for v in values)  # type: ignore[return-value]


def twist_to_tuple(msg) -> tuple[float, float, float, float, float, float]:
    """geometry_msgs/Twist (or the .twist of a TwistStamped) -> its six components, as sent (NaN kept)."""
    return (msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z)


def tuple_to_twist(values, msg) -> None:
    msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z = (float(v) for v in values)


def header_stamp(msg) -> Optional[float]:
    header = getattr(msg, "header", None)
    return None if header is None else stamp_to_s(header.stamp)

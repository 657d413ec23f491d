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


_STRING_HEADER = b"\x00\x01\x00\x00"   # CDR, little-endian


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


class _Cdr:
    """A reader of one serialized message (CDR, XCDR1, what ``raw=True`` subscriptions hand over): a 4-byte
    encapsulation header (byte 1: 1 little-endian, 0 big-endian), then the fields in order, each aligned to
    its own size (at most 8) counted from the end of the header. Reading past the end is a MessageError
    naming ``what``."""

    def __init__(self, buf, what: str) -> None:
        self.view, self.what = memoryview(buf), what
        if len(self.view) < 4 or self.view[0] != 0 or self.view[1] not in (0, 1):
            raise MessageError(f"{what} message is not CDR (bad encapsulation header)")
        self.order = "<" if self.view[1] == 1 else ">"
        self._u32 = struct.Struct(self.order + "I")
        self.pos = 4

    def _take(self, size: int, align: int) -> int:
        self.pos += -(self.pos - 4) % align
        at = self.pos
        if at + size > len(self.view):
            raise MessageError(f"{self.what} message truncated at byte {at} of {len(self.view)}")
        self.pos += size
        return at

    def uint32(self) -> int:
        return self._u32.unpack_from(self.view, self._take(4, 4))[0]

    def int32(self) -> int:
        value = self.uint32()
        return value - (1 << 32) if value >= 1 << 31 else value

    def uint8(self) -> int:
        return self.view[self._take(1, 1)]

    def stamp_s(self) -> float:
        sec = self.int32()
        return float(sec) + float(self.uint32()) * 1e-9

    def string(self) -> str:
        n = self.uint32()
        if n == 0 or self.pos + n > len(self.view):
            raise MessageError(f"{self.what} message truncated or malformed: a string of {n} bytes at byte {self.pos}")
        text = bytes(self.view[self.pos:self.pos + n - 1]).decode("utf-8", "replace")
        self.pos += n
        return text

    def float64s(self, n: int) -> tuple[float, ...]:
        return struct.unpack_from(f"{self.order}{n}d", self.view, self._take(8 * n, 8))

    def skip_float64s(self, n: int) -> None:
        self._take(8 * n, 8)

    def octets(self) -> memoryview:
        """A uint8[] (or byte[]) sequence: a view of the buffer, not a copy."""
        n = self.uint32()
        if self.pos + n > len(self.view):
            raise MessageError(f"{self.what} data truncated: {len(self.view) - self.pos} bytes in the message, "
                               f"it says {n}")
        self.pos += n
        return self.view[self.pos - n:self.pos]


def image_from_cdr(buf: bytes) -> RawImage:
    """A serialized sensor_msgs/Image -> its fields, without building the Python message (which copies the
    pixels into an array.array): the pixels stay in ``buf``. The fields: header.stamp (int32 sec, uint32
    nanosec), header.frame_id, height, width (uint32), encoding, is_bigendian (uint8), step (uint32), data.
    A message that ends early or is not CDR is a MessageError."""
    cdr = _Cdr(buf, "image")
    stamp_s, frame_id = cdr.stamp_s(), cdr.string()
    height, width, encoding = cdr.uint32(), cdr.uint32(), cdr.string()
    is_bigendian, step = cdr.uint8(), cdr.uint32()
    return RawImage(stamp_s, frame_id, height, width, encoding, is_bigendian, step, cdr.octets())


def string_message(text: str) -> bytes:
    """A std_msgs/String serialized (CDR, little-endian): what ``Publisher.publish`` takes as bytes. Byte for
    byte what rclpy's serializer writes, without building the message and converting it (0.1 ms for a
    tracks message of 2 kB here, half of what publishing it cost)."""
    data = text.encode("utf-8")
    return _STRING_HEADER + struct.pack("<I", len(data) + 1) + data + b"\x00"


def odometry_from_cdr(buf: bytes) -> tuple[tuple[float, float, float, float, float, float], str]:
    """A serialized nav_msgs/Odometry -> ((stamp_s, x, y, yaw, v_mps, w_radps), child_frame_id), validated as
    ``odometry_to_tuple`` does, without building the Python message (five nested messages and two 36-value
    covariance arrays: 0.19 ms here, most of receiving it). The fields: header (stamp, frame_id),
    child_frame_id, pose (position xyz, orientation xyzw, covariance[36]), twist (linear xyz, angular xyz,
    covariance[36])."""
    cdr = _Cdr(buf, "odometry")
    stamp_s = cdr.stamp_s()
    cdr.string()                       # header.frame_id: the odom frame, not checked here
    child_frame_id = cdr.string()
    px, py, _, qx, qy, qz, qw = cdr.float64s(7)
    cdr.skip_float64s(36)
    vx, _, _, _, _, wz = cdr.float64s(6)
    cdr.skip_float64s(36)
    return _planar_odometry(stamp_s, px, py, (qx, qy, qz, qw), vx, wz), child_frame_id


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
    return _planar_odometry(stamp_to_s(msg.header.stamp), p.x, p.y, (q.x, q.y, q.z, q.w), tw.linear.x, tw.angular.z)


def _planar_odometry(stamp_s: float, x: float, y: float, quat: tuple[float, float, float, float], vx: float,
                     wz: float) -> tuple[float, float, float, float, float, float]:
    # every field read must be finite: atan2 can turn an infinite quaternion component into a finite yaw
    if not all(math.isfinite(f) for f in (x, y, vx, wz, *quat)):
        raise MessageError("odometry has a non-finite field")
    if math.fsum(c * c for c in quat) < 1e-12:
        raise MessageError("odometry orientation is a zero quaternion")
    values = (stamp_s, x, y, yaw_from_quaternion(*quat), vx, wz)
    if not all(math.isfinite(f) for f in values):
        raise MessageError("odometry has a non-finite field")
    return tuple(float(f) for f in values)  # type: ignore[return-value]


def twist_to_tuple(msg) -> tuple[float, float, float, float, float, float]:
    """geometry_msgs/Twist (or the .twist of a TwistStamped) -> its six components, as sent (NaN kept)."""
    return (msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z)


def tuple_to_twist(values, msg) -> None:
    msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z = (float(v) for v in values)


def header_stamp(msg) -> Optional[float]:
    header = getattr(msg, "header", None)
    return None if header is None else stamp_to_s(header.stamp)

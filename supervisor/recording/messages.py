"""Recorded samples -> ROS 2 messages (rosbags' typestore: CDR and message definitions, no ROS install).

The same topics and types as the live graph (SPEC 5): CompressedImage frames, Odometry, the Twist type in use
for the commands in and out, the papers' MarkerArray, and the tracks / state JSON as std_msgs/String.
"""
from __future__ import annotations

import io
import json
import math
from typing import Iterable

import numpy as np
from PIL import Image
from rosbags.typesys import Stores, get_typestore

from perception.codec import encode_frame
from perception.types import Forecast, Frame, Track

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types

HORIZON_COLOURS = [(0.0, 0.3, 1.0), (0.0, 0.8, 0.0), (1.0, 0.0, 0.0)]  # 1 / 3 / 5 s, as the live markers
STATIC_COLOUR = (0.6, 0.6, 0.6)
DYNAMIC_COLOUR = (1.0, 0.6, 0.0)
MARKER = T["visualization_msgs/msg/Marker"]


def stamp(t_s: float):
    sec = math.floor(t_s)
    return T["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=min(999_999_999, int(round((t_s - sec) * 1e9))))


def header(t_s: float, frame_id: str):
    return T["std_msgs/msg/Header"](stamp=stamp(t_s), frame_id=frame_id)


def jpeg(rgb: np.ndarray, quality: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=int(quality))
    return buf.getvalue()


def compressed_image(t_s: float, rgb: np.ndarray, quality: int, frame_id: str = "camera_color_optical_frame"):
    data = np.frombuffer(jpeg(rgb, quality), dtype=np.uint8)
    return T["sensor_msgs/msg/CompressedImage"](header=header(t_s, frame_id), format="jpeg", data=data)


def _quat_z(yaw: float):
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _vec(x=0.0, y=0.0, z=0.0):
    return T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _point(x=0.0, y=0.0, z=0.0):
    return T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))


def odometry(values: tuple, frame_id: str = "odom", child_frame_id: str = "base_link"):
    """``values`` = (stamp_s, x, y, yaw, v_mps, w_radps), as the service's on_odom."""
    t_s, x, y, yaw, v, w = values
    pose = T["geometry_msgs/msg/Pose"](position=_point(x, y), orientation=_quat_z(yaw))
    twist = T["geometry_msgs/msg/Twist"](linear=_vec(v), angular=_vec(z=w))
    cov = np.zeros(36, dtype=np.float64)
    return T["nav_msgs/msg/Odometry"](
        header=header(t_s, frame_id), child_frame_id=child_frame_id,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov.copy()))


def twist_type(stamped: bool) -> str:
    return "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"


def twist(t_s: float, cmd: tuple, stamped: bool, frame_id: str = "base_link"):
    """``cmd`` = the six Twist components (linear x y z, angular x y z), as supervisor.gate.Command.as_tuple()."""
    lx, ly, lz, ax, ay, az = (float(c) for c in cmd)
    tw = T["geometry_msgs/msg/Twist"](linear=_vec(lx, ly, lz), angular=_vec(ax, ay, az))
    return T["geometry_msgs/msg/TwistStamped"](header=header(t_s, frame_id), twist=tw) if stamped else tw


def text(payload: dict):
    return T["std_msgs/msg/String"](data=json.dumps(payload, allow_nan=False, default=str))


def scene_json(t_s: float, tracks: Iterable[Track], forecasts: Iterable[Forecast], robot, frame_id: str) -> dict:
    """The tracks topic's JSON (perception.codec), so a recording decodes like the live topic."""
    return encode_frame(Frame(t_s, (), tuple(tracks), tuple(forecasts), robot), frame_id)


def _marker(t_s: float, frame_id: str, ns: str, mid: int, mtype: int, xy, z: float, rgb, scale, yaw: float = 0.0):
    zero = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
    return MARKER(
        header=header(t_s, frame_id), ns=ns, id=int(mid), type=mtype, action=MARKER.ADD,
        pose=T["geometry_msgs/msg/Pose"](position=_point(xy[0], xy[1], z), orientation=_quat_z(yaw)),
        scale=_vec(*scale), color=T["std_msgs/msg/ColorRGBA"](r=rgb[0], g=rgb[1], b=rgb[2], a=1.0),
        lifetime=zero, frame_locked=False, points=[], colors=[], texture_resource="",
        texture=T["sensor_msgs/msg/CompressedImage"](header=header(0.0, ""), format="", data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text="", mesh_resource="",
        mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def markers(t_s: float, tracks: Iterable[Track], forecasts: Iterable[Forecast], frame_id: str = "odom"):
    """The papers' display, as supervisor/ros/markers.py draws it live (DELETEALL first)."""
    clear = _marker(t_s, frame_id, "", 0, MARKER.SPHERE, (0.0, 0.0), 0.0, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    clear.action = MARKER.DELETEALL
    out = [clear]
    by_id = {f.track_id: f for f in forecasts}
    for tr in tracks:
        if tr.dynamic and tr.speed_mps > 0.05:
            out.append(_marker(t_s, frame_id, "tracks", tr.id, MARKER.ARROW, tr.position, tr.z_m, DYNAMIC_COLOUR,
                               (max(0.2, tr.speed_mps), 0.08, 0.08), tr.heading_rad))
        else:
            out.append(_marker(t_s, frame_id, "tracks", tr.id, MARKER.SPHERE, tr.position, tr.z_m,
                               DYNAMIC_COLOUR if tr.dynamic else STATIC_COLOUR, (0.3, 0.3, 0.3)))
        fc = by_id.get(tr.id)
        for k, p in enumerate(p for p in (fc.predictions if fc else ()) if p.horizon_s > 0):
            rgb = HORIZON_COLOURS[min(k, len(HORIZON_COLOURS) - 1)]
            out.append(_marker(t_s, frame_id, f"prediction_{p.horizon_s:g}s", tr.id, MARKER.SPHERE, p.position,
                               tr.z_m, rgb, (0.2, 0.2, 0.2)))
            if p.collision:
                out.append(_marker(t_s, frame_id, f"collision_{p.horizon_s:g}s", tr.id, MARKER.SPHERE, p.position,
                                   tr.z_m, (0.0, 0.0, 0.0), (0.45, 0.45, 0.45)))
    return T["visualization_msgs/msg/MarkerArray"](markers=out)

"""An episode recording read back (rosbags' reader): the robot's path, the commands, the scenes, the frames.

What ``deepspatial events plot`` and the dashboard's event page need, as plain values: no ROS types leak out.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from rosbags.highlevel import AnyReader

from perception.codec import decode_frame
from perception.types import Frame
from supervisor.recording.messages import TYPESTORE


class RecordingError(ValueError):
    """The recording is missing or cannot be read."""


def _s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


@dataclass
class Recording:
    path: Path
    odom: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # t, x, y, yaw, v
    cmd_in: list[tuple[float, float, float]] = field(default_factory=list)   # t, linear x, angular z
    cmd_out: list[tuple[float, float, float]] = field(default_factory=list)
    scenes: list[Frame] = field(default_factory=list)
    states: list[dict] = field(default_factory=list)
    frames: list[tuple[float, bytes]] = field(default_factory=list)  # t, JPEG
    # every frame's log time (ns), topic and camera, read even when ``frames`` is not: the index read_frame
    # seeks by (a frame's topic is its camera's; the camera's name is its MCAP channel's, else the topic)
    frame_log_ns: list[int] = field(default_factory=list)
    frame_topics: list[str] = field(default_factory=list)
    frame_cameras: list[str] = field(default_factory=list)
    frame_topic: Optional[str] = None  # the last frame's (one camera: every frame's)


def recording_path(stored: str | Path, root: str | Path) -> Path:
    """A recording path read from the event log, resolved (symlinks followed) and refused (RecordingError)
    unless it lies under the recordings folder ``root``: a row of the log must not open any file it names."""
    base = Path(root).resolve()
    try:
        p = (base / stored).resolve()  # a relative path is under the root; an absolute one replaces it
    except (OSError, ValueError) as err:  # a NUL byte, a symlink loop
        raise RecordingError(f"{stored!r:.200}: not a usable path: {err}") from None
    if not p.is_relative_to(base):
        raise RecordingError(f"{stored}: not under the recordings folder {base}; refused")
    return p


def read_recording(path: str | Path, *, frames: bool = True, root: Optional[str | Path] = None) -> Recording:
    """Read one recording written by ``supervisor.recording.bagfile`` (or any MCAP with the same topics);
    with ``root`` (the recordings folder), only a path under it (``recording_path``)."""
    p = Path(path) if root is None else recording_path(path, root)
    if not p.is_file():
        raise RecordingError(f"{p}: no recording there (removed by the quota, or never written)")
    rec = Recording(p)
    try:
        cameras = _camera_names(p)
        with AnyReader([p], default_typestore=TYPESTORE) as reader:
            for conn, t_ns, raw in reader.messages():
                t = t_ns * 1e-9
                topic, kind = conn.topic, conn.msgtype
                if kind == "sensor_msgs/msg/CompressedImage":
                    rec.frame_log_ns.append(t_ns)
                    rec.frame_topics.append(topic)
                    rec.frame_cameras.append(cameras.get(topic, topic))
                    rec.frame_topic = topic
                    if frames:
                        rec.frames.append((t, bytes(reader.deserialize(raw, kind).data)))
                    continue
                msg = reader.deserialize(raw, kind)
                if kind == "nav_msgs/msg/Odometry":
                    q = msg.pose.pose.orientation
                    yaw = 2.0 * math.atan2(q.z, q.w)
                    rec.odom.append((t, msg.pose.pose.position.x, msg.pose.pose.position.y, yaw,
                                     msg.twist.twist.linear.x))
                elif kind in ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"):
                    tw = msg.twist if kind.endswith("Stamped") else msg
                    (rec.cmd_out if topic.endswith("/cmd_vel") else rec.cmd_in).append(
                        (t, tw.linear.x, tw.angular.z))
                elif topic.endswith("/tracks"):
                    rec.scenes.append(decode_frame(json.loads(msg.data)))
                elif topic.endswith("/state"):
                    rec.states.append(json.loads(msg.data))
    except (OSError, ValueError, KeyError) as err:
        raise RecordingError(f"{p}: cannot read it: {err}") from None
    except Exception as err:  # rosbags' own reader errors
        raise RecordingError(f"{p}: cannot read it: {type(err).__name__}: {err}") from None
    return rec


def _camera_names(p: Path) -> dict[str, str]:
    """Frame topic -> its camera's name, from the channels' metadata in the MCAP summary (one seek)."""
    from mcap.reader import make_reader

    try:
        with open(p, "rb") as stream:
            summary = make_reader(stream).get_summary()
    except Exception:  # noqa: BLE001 - no summary (a foreign file): the topics name the cameras
        return {}
    if summary is None:
        return {}
    return {c.topic: c.metadata["camera"] for c in summary.channels.values() if "camera" in (c.metadata or {})}


def read_frame(path: str | Path, topic: str, log_ns: int) -> bytes:
    """One frame's JPEG by its log time (from ``Recording.frame_log_ns``): mcap's seeking reader opens only
    the chunk that holds it, not the whole file (a page of frames would otherwise read it once per frame)."""
    from mcap.reader import make_reader

    p = Path(path)
    try:
        with open(p, "rb") as stream:
            for _, _, message in make_reader(stream).iter_messages(topics=[topic], starting_at=log_ns,
                                                                    ending_before=log_ns + 1):
                return bytes(TYPESTORE.deserialize_cdr(message.data, "sensor_msgs/msg/CompressedImage").data)
    except OSError as err:
        raise RecordingError(f"{p}: cannot read it: {err}") from None
    except Exception as err:  # mcap's own reader errors (a truncated or corrupt file)
        raise RecordingError(f"{p}: cannot read it: {type(err).__name__}: {err}") from None
    raise RecordingError(f"{p}: no frame on {topic} at {log_ns} ns")


def scene_at(rec: Recording, t_s: float) -> Optional[Frame]:
    """The last scene at or before ``t_s`` (the one the supervisor decided on)."""
    best = None
    for f in rec.scenes:
        if f.stamp_s <= t_s + 1e-9:
            best = f
    return best

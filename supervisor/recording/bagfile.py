"""One recording as an MCAP file of ROS 2 messages: CDR from rosbags' typestore, the container from ``mcap``.

Written to ``<name>.mcap.part`` and renamed when complete, so a reader (the dashboard, an export, the quota)
never sees half a file. Foxglove and ``ros2 bag`` open the result as they would a recorded bag.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Optional

from mcap.writer import CompressionType, Writer

from supervisor.private_files import open_private
from supervisor.recording.messages import TYPESTORE


def write_mcap(path: str | Path, messages: Iterable[tuple[str, str, float, Any]],
               channel_metadata: Optional[dict[str, dict[str, str]]] = None) -> int:
    """Write ``(topic, msgtype, stamp_s, message)`` tuples (log time = stamp) to ``path``; returns its bytes.
    ``channel_metadata``: a topic's channel metadata (a frame topic's camera name)."""
    path = Path(path)
    part = path.with_name(path.name + ".part")
    schemas: dict[str, int] = {}
    channels: dict[str, int] = {}
    try:
        with open_private(part) as stream:  # 0600: what the camera saw is the service user's only
            w = Writer(stream, compression=CompressionType.ZSTD)
            w.start(profile="ros2", library="deepspatial")
            for topic, msgtype, t_s, msg in messages:
                if msgtype not in schemas:
                    msgdef, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
                    schemas[msgtype] = w.register_schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
                if topic not in channels:
                    channels[topic] = w.register_channel(topic=topic, message_encoding="cdr",
                                                         schema_id=schemas[msgtype],
                                                         metadata=(channel_metadata or {}).get(topic, {}))
                ns = int(round(t_s * 1e9))
                w.add_message(channel_id=channels[topic], log_time=ns, publish_time=ns,
                              data=bytes(TYPESTORE.serialize_cdr(msg, msgtype)))
            w.finish()
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)
    return path.stat().st_size

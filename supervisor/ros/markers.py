"""The papers' display as a visualization_msgs/MarkerArray (SPEC 5).

Spheres for static objects, arrows along the heading for dynamic ones, predicted positions at the
horizons in blue / green / red (1 / 3 / 5 s; further horizons reuse red), and a black sphere where a
collision is predicted. Every array starts with DELETEALL so markers of vanished tracks disappear.
"""
from __future__ import annotations

import math
from typing import Iterable

from visualization_msgs.msg import Marker, MarkerArray

from perception.types import Forecast, Track
from supervisor.ros import ros_io

HORIZON_COLOURS = [(0.0, 0.3, 1.0), (0.0, 0.8, 0.0), (1.0, 0.0, 0.0)]
STATIC_COLOUR = (0.6, 0.6, 0.6)
DYNAMIC_COLOUR = (1.0, 0.6, 0.0)


def _marker(frame_id: str, stamp_s: float, ns: str, mid: int, mtype: int, xy, z: float, rgb, scale) -> Marker:
    m = Marker()
    m.header.frame_id = frame_id
    ros_io.s_to_stamp(stamp_s, m.header.stamp)
    m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float(xy[0]), float(xy[1]), float(z)
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = scale
    m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, 1.0)
    return m


def build_markers(tracks: Iterable[Track], forecasts: Iterable[Forecast], stamp_s: float,
                  frame_id: str = "odom") -> MarkerArray:
    out = MarkerArray()
    clear = Marker()
    clear.action = Marker.DELETEALL
    out.markers.append(clear)
    by_id = {f.track_id: f for f in forecasts}
    for tr in tracks:
        z = tr.z_m
        if tr.dynamic and tr.speed_mps > 0.05:
            m = _marker(frame_id, stamp_s, "tracks", tr.id, Marker.ARROW, tr.position, z, DYNAMIC_COLOUR,
                        (max(0.2, tr.speed_mps), 0.08, 0.08))
            yaw = tr.heading_rad
            m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        else:
            m = _marker(frame_id, stamp_s, "tracks", tr.id, Marker.SPHERE, tr.position, z,
                        DYNAMIC_COLOUR if tr.dynamic else STATIC_COLOUR, (0.3, 0.3, 0.3))
        out.markers.append(m)
        fc = by_id.get(tr.id)
        if fc is None:
            continue
        for k, p in enumerate(p for p in fc.predictions if p.horizon_s > 0):
            rgb = HORIZON_COLOURS[min(k, len(HORIZON_COLOURS) - 1)]
            out.markers.append(_marker(frame_id, stamp_s, f"prediction_{p.horizon_s:g}s", tr.id, Marker.SPHERE,
                                       p.position, z, rgb, (0.2, 0.2, 0.2)))
            if p.collision:
                out.markers.append(_marker(frame_id, stamp_s, f"collision_{p.horizon_s:g}s", tr.id, Marker.SPHERE,
                                           p.position, z, (0.0, 0.0, 0.0), (0.45, 0.45, 0.45)))
    return out

"""The MarkerArray follows the papers' display: sphere/arrow per track, coloured horizons, black collisions."""
import pytest

pytest.importorskip("rclpy")
from visualization_msgs.msg import Marker  # noqa: E402

from perception.types import Forecast, Prediction, Track, TrackState  # noqa: E402
from supervisor.ros.markers import build_markers  # noqa: E402


def _track(tid, dynamic, v):
    return Track(tid, "person" if dynamic else "bottle", dynamic, dynamic, TrackState.CONFIRMED, (2.0, 0.0), v,
                 (0.0, 0.0), (0.01, 0, 0, 0.01), 5, 0, 1.0, 3.0)


def test_markers_show_tracks_predictions_and_collisions():
    tracks = [_track(1, True, (-1.0, 0.0)), _track(2, False, (0.0, 0.0))]
    preds = tuple(Prediction(1, h, (2.0 - h, 0.0), 0.1 * h, (0.0, 0.0), abs(2.0 - h), abs(2.0 - h) < 0.5)
                  for h in (1.0, 3.0, 5.0))
    arr = build_markers(tracks, [Forecast(1, preds, 2.0, 0.0, True, 0.5)], 10.0)
    ms = arr.markers
    assert ms[0].action == Marker.DELETEALL
    by_ns = {(m.ns, m.id): m for m in ms[1:]}
    assert by_ns[("tracks", 1)].type == Marker.ARROW
    assert by_ns[("tracks", 2)].type == Marker.SPHERE
    colours = [(by_ns[(f"prediction_{h}s", 1)].color.b, by_ns[(f"prediction_{h}s", 1)].color.g,
                by_ns[(f"prediction_{h}s", 1)].color.r) for h in ("1", "3", "5")]
    assert colours[0][0] == 1.0 and colours[1][1] > 0.5 and colours[2][2] == 1.0  # blue, green, red
    black = [m for m in ms if m.ns.startswith("collision_")]
    assert len(black) == 0  # distances 1, 1, 3: no horizon below 0.5 m
    preds2 = (Prediction(1, 1.0, (0.2, 0.0), 0.1, (0.0, 0.0), 0.2, True),)
    arr2 = build_markers(tracks[:1], [Forecast(1, preds2, 1.0, 0.2, True, 0.5)], 10.0)
    black = [m for m in arr2.markers if m.ns.startswith("collision_")]
    assert len(black) == 1 and (black[0].color.r, black[0].color.g, black[0].color.b) == (0.0, 0.0, 0.0)

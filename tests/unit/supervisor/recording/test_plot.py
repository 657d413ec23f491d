"""`events plot`'s picture: where the object was when the episode opened, arrows for the direction of travel,
forecasts in their track's colour, and every marker in the legend."""
from pathlib import Path

import matplotlib.colors as mcolors
import matplotlib.pyplot as plt
import pytest

from perception.types import Forecast, Frame, Prediction, RobotState, Track, TrackState
from supervisor.recording import plot
from supervisor.recording.reading import Recording


def _track(tid, x, y, vx, vy, t):
    return Track(tid, "person", True, True, TrackState.CONFIRMED, (x, y), (vx, vy), (0.0, 0.0),
                 (0.01, 0.0, 0.0, 0.01), 5, 0, 1.0, t)


def _forecast(tid, x, y, vx, vy):
    return Forecast(tid, tuple(Prediction(tid, h, (x + vx * h, y + vy * h), 0.1 * h, (0.5 * h, 0.0), 1.0, h == 5.0)
                               for h in (0.0, 1.0, 3.0, 5.0)), 4.0, 0.2, True, 0.7)


def _recording():
    """Two walkers over 3 s at 10 Hz while the robot drives along x; the episode (track 7) opens at t = 2 s."""
    rec = Recording(Path(""))
    for i in range(31):
        t = 0.1 * i
        rec.odom.append((t, 0.5 * t, 0.0, 0.0, 0.5))
        rec.cmd_in.append((t, 0.5, 0.0))
        rec.cmd_out.append((t, 0.5 if t < 2.0 else 0.0, 0.0))
        people = (_track(7, 4.0, 3.0 - 0.8 * t, 0.0, -0.8, t), _track(9, 6.0 - 0.5 * t, -2.0, -0.5, 0.0, t))
        fcs = (_forecast(7, 4.0, 3.0 - 0.8 * t, 0.0, -0.8), _forecast(9, 6.0 - 0.5 * t, -2.0, -0.5, 0.0))
        rec.scenes.append(Frame(t, (), people, fcs, RobotState(0.5 * t, 0.0, 0.0, 0.5, 0.0, t)))
    return rec


ROW = {"id": 4, "start_s": 2.0, "end_s": 2.8, "class_name": "person", "track_id": 7, "horizon_s": 5.0,
       "predicted_distance_m": 0.3, "decision": "stop"}


@pytest.fixture()
def drawn(tmp_path, monkeypatch):
    figures = []
    real_close = plt.close
    monkeypatch.setattr(plot.plt, "close", lambda fig: figures.append(fig))  # keep the figure to inspect it
    out = plot.plot_episode(ROW, _recording(), tmp_path / "event.png")
    yield out, figures[0]
    real_close(figures[0])


def test_every_marker_is_in_the_legend(drawn):
    out, _ = drawn
    legend = out["legend"]
    for label in ("robot path (arrows: direction)", "robot when the episode opened (stop)", "track 7 (this episode)",
                  "track 9", "track's last position", "track 7 when the episode opened", "forecast at 1 s (its track's colour)",
                  "forecast at 3 s (its track's colour)", "forecast at 5 s (its track's colour)", "robot at each horizon",
                  "forecast uncertainty (1 sigma)"):
        assert label in legend, legend
    assert Path(out["path"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_object_at_the_opening_the_arrows_and_forecasts_in_their_tracks_colour(drawn):
    out, fig = drawn
    top = fig.axes[0]
    lines = {line.get_label(): line for line in top.get_lines()}
    star = lines["track 7 when the episode opened"]
    assert (star.get_xdata()[0], star.get_ydata()[0]) == pytest.approx((4.0, 3.0 - 0.8 * 2.0))
    colour = {tid: mcolors.to_hex(lines[f"track {tid}" + (" (this episode)" if tid == 7 else "")].get_color())
              for tid in (7, 9)}
    assert colour[7] != colour[9]
    # each forecast point at the opening sits in its track's colour (1, 3, 5 s for both tracks)
    for tid, (x0, y0, vx, vy) in {7: (4.0, 1.4, 0.0, -0.8), 9: (5.0, -2.0, -0.5, 0.0)}.items():
        for h in (1.0, 3.0, 5.0):
            at = [line for line in top.get_lines() if len(line.get_xdata()) == 1 and line.get_marker() in "o^D"
                  and (line.get_xdata()[0], line.get_ydata()[0]) == pytest.approx((x0 + vx * h, y0 + vy * h))]
            assert at and all(mcolors.to_hex(line.get_color()) == colour[tid] for line in at), (tid, h)
    arrows = [a for a in top.texts if getattr(a, "arrow_patch", None) is not None]
    assert len(arrows) >= 3 * 3  # the robot's path and both tracks carry arrowheads
    assert out["forecasts"] == 6 and out["tracks"] == [7, 9]

"""``deepspatial events plot ID``: one episode as a picture (PNG, matplotlib's Agg: no display).

Top: the scene from above in the odom frame: the robot's path and each object's track, with arrows for the
direction of travel, each track in its own colour (this episode's bold); where the robot and the object were
when the episode opened (a black cross, a star); the forecasts made then, in their track's colour, one marker
shape per horizon (1 / 3 / 5 s), with their uncertainty circles and the robot's own predicted position at each
horizon (hollow squares). Every marker is in the legend. Below: the commanded speed in (navigation) and out
(the gate) over time, with the episode's start and end marked. Without a recording (switched off, removed by
the quota) the episode's navigation snapshot draws what it can.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from supervisor.recording.reading import Recording, scene_at  # noqa: E402


def _from_snapshot(row: dict) -> Recording:
    snap = row.get("snapshot") or {}
    rec = Recording(Path(""))
    for o in snap.get("odom", []):
        if o.get("x") is not None and o.get("y") is not None:
            rec.odom.append((o["stamp_s"], o["x"], o["y"], o.get("yaw") or 0.0, o.get("v_mps") or 0.0))
    for c in snap.get("commands", []):
        cin, cout = c.get("in") or [0.0] * 6, c.get("out") or [0.0] * 6
        rec.cmd_in.append((c["stamp_s"], cin[0] or 0.0, cin[-1] or 0.0))
        rec.cmd_out.append((c["stamp_s"], cout[0] or 0.0, cout[-1] or 0.0))
    return rec


def plot_episode(row: dict, rec: Optional[Recording], out) -> dict:
    """Draw episode ``row`` (an ``EventReader.get`` row) from ``rec`` (or its snapshot) into ``out`` (a path or a
    binary file).

    Returns what was drawn: ``{"path", "tracks": [ids], "forecasts": n, "legend": [labels],
    "source": "recording" | "snapshot"}``.
    """
    source = "recording" if rec is not None else "snapshot"
    rec = rec if rec is not None else _from_snapshot(row)
    t_open = float(row["start_s"])
    t_end = float(row["end_s"] if row.get("end_s") is not None else t_open)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 9), gridspec_kw={"height_ratios": [3, 1]})
    drawn = {"tracks": _draw_paths(top, row, rec, t_open), "forecasts": _draw_forecasts(top, row, rec, t_open)}
    top.set_aspect("equal", adjustable="datalim")
    top.grid(True, alpha=0.3)
    top.set_xlabel("x (m, odom)")
    top.set_ylabel("y (m, odom)")
    dist = row.get("predicted_distance_m")
    top.set_title(f"event {row['id']}: {row.get('class_name')} track {row.get('track_id')}, horizon "
                  f"{row.get('horizon_s'):g} s, predicted {dist if dist is None else round(dist, 2)} m, "
                  f"{row.get('decision')} ({source})", fontsize=10)
    handles, labels = top.get_legend_handles_labels()
    drawn["legend"] = labels
    if handles:  # outside the scene, below it: the legend never hides a track
        top.legend(handles, labels, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3,
                   frameon=False)
    _draw_speeds(bottom, rec, t_open, t_end)
    fig.tight_layout()
    if isinstance(out, (str, Path)):
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100, format="png")
    plt.close(fig)
    return {"path": str(out) if isinstance(out, Path) else None, "source": source, **drawn}


#: Track colours (matplotlib's tab10 without black-ish grey): a track keeps its colour for its forecasts.
TRACK_COLOURS = ("tab:orange", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                 "tab:cyan", "tab:red")
#: One marker shape per forecast horizon, in horizon order (1 / 3 / 5 s by default).
HORIZON_MARKERS = ("o", "^", "D", "P", "X")


def _track_colours(track_ids, episode_track) -> dict:
    """This episode's track first (orange, as the live marker of a dynamic object), the others in turn."""
    ordered = ([episode_track] if episode_track in track_ids else []) + [t for t in sorted(track_ids)
                                                                          if t != episode_track]
    return {tid: TRACK_COLOURS[i % len(TRACK_COLOURS)] for i, tid in enumerate(ordered)}


def _arrows(ax, xs, ys, colour, count: int = 4, lw: float = 1.5) -> None:
    """Arrowheads along a path, evenly by point index, pointing the way it was travelled."""
    n = len(xs)
    if n < 2:
        return
    for k in range(1, count + 1):
        i = min(max(1, round(k * (n - 1) / (count + 1))), n - 1)
        if (xs[i], ys[i]) != (xs[i - 1], ys[i - 1]):
            ax.annotate("", xy=(xs[i], ys[i]), xytext=(xs[i - 1], ys[i - 1]),
                        arrowprops={"arrowstyle": "-|>", "color": colour, "lw": lw, "mutation_scale": 14})


def _draw_paths(top, row: dict, rec: Recording, t_open: float) -> list[int]:
    """The robot's path and where it was at the episode; every track's path in its colour with arrows, this
    episode's bold, its last position a dot and the object's position when the episode opened a star.
    Returns the track ids drawn."""
    if rec.odom:
        xs, ys = [o[1] for o in rec.odom], [o[2] for o in rec.odom]
        top.plot(xs, ys, "-", color="black", lw=2, label="robot path (arrows: direction)")
        _arrows(top, xs, ys, "black")
        stop = min(rec.odom, key=lambda o: abs(o[0] - t_open))
        top.plot(stop[1], stop[2], "kx", ms=14, mew=3, label=f"robot when the episode opened ({row.get('decision')})")
    paths: dict[int, list] = {}
    for f in rec.scenes:
        for tr in f.tracks:
            paths.setdefault(tr.id, []).append(tr.position)
    episode_track = row.get("track_id")
    colours = _track_colours(list(paths), episode_track)
    for tid, pts in sorted(paths.items(), key=lambda kv: kv[0] == episode_track):  # this episode's on top
        mine = tid == episode_track
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        top.plot(xs, ys, "-", lw=2.5 if mine else 1.2, color=colours[tid],
                 label=f"track {tid}" + (" (this episode)" if mine else ""))
        _arrows(top, xs, ys, colours[tid], lw=1.5 if mine else 1.0)
        top.plot(xs[-1], ys[-1], "o", color=colours[tid], ms=5)
    if paths:
        top.plot([], [], "o", color="0.4", ms=5, ls="none", label="track's last position")
    scene = scene_at(rec, t_open)
    opened = next((tr for tr in (scene.tracks if scene else ()) if tr.id == episode_track), None)
    if opened is not None:
        top.plot(opened.position[0], opened.position[1], "*", color=colours.get(opened.id, "tab:orange"), ms=18,
                 mec="black", mew=1.0, ls="none", label=f"track {opened.id} when the episode opened")
    return sorted(paths)


def _draw_forecasts(top, row: dict, rec: Recording, t_open: float) -> int:
    """The forecasts of the scene when the episode opened, each in its track's colour with one marker shape per
    horizon, their uncertainty circles and the robot's predicted positions; returns how many."""
    scene = scene_at(rec, t_open)
    if scene is None:
        return 0
    colours = _track_colours({tr.id for f in rec.scenes for tr in f.tracks} | {fc.track_id for fc in scene.forecasts},
                             row.get("track_id"))
    n = 0
    horizons: list[float] = []
    for fc in scene.forecasts:
        colour = colours[fc.track_id]
        for k, p in enumerate(p for p in fc.predictions if p.horizon_s > 0):
            marker = HORIZON_MARKERS[min(k, len(HORIZON_MARKERS) - 1)]
            if p.horizon_s not in horizons:
                horizons.append(p.horizon_s)
            top.plot(p.position[0], p.position[1], marker, color=colour, mec="black", mew=0.6, ms=8, ls="none")
            top.add_patch(Circle(p.position, max(p.sigma_m, 0.05), fill=False, color=colour, lw=0.8, ls="--"))
            top.plot(p.robot_position[0], p.robot_position[1], "s", color="black", ms=5, mfc="none", ls="none")
            n += 1
    for k, h in enumerate(horizons):  # the legend's key to the shapes, drawn in neutral grey
        top.plot([], [], HORIZON_MARKERS[min(k, len(HORIZON_MARKERS) - 1)], color="0.6", mec="black", mew=0.6,
                 ms=8, ls="none", label=f"forecast at {h:g} s (its track's colour)")
    if n:
        top.plot([], [], "s", color="black", ms=5, mfc="none", ls="none", label="robot at each horizon")
        top.add_line(Line2D([], [], color="0.4", lw=0.8, ls="--", label="forecast uncertainty (1 sigma)"))
    return n


def _draw_speeds(bottom, rec: Recording, t_open: float, t_end: float) -> None:
    """Commanded speed in and out over time, the episode's opening and closing marked."""
    for series, name, style in ((rec.cmd_in, "speed in (navigation)", "--"), (rec.cmd_out, "speed out (gate)", "-")):
        if series:
            bottom.plot([c[0] - t_open for c in series], [c[1] for c in series], style, label=name)
    bottom.axvline(0.0, color="red", lw=1, label="episode opens")
    if t_end > t_open:
        bottom.axvline(t_end - t_open, color="red", lw=1, ls=":", label="episode closes")
    bottom.set_xlabel("time from the episode (s)")
    bottom.set_ylabel("linear x (m/s)")
    bottom.grid(True, alpha=0.3)
    bottom.legend(fontsize=8, loc="best")

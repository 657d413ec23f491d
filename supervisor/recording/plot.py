"""``deepspatial events plot ID``: one episode as a picture (PNG, matplotlib's Agg: no display).

Top: the scene from above in the odom frame: the robot's path over the recording, each object's track, the
1 / 3 / 5 s forecasts made when the episode opened (blue / green / red, as the live markers) with their
uncertainty circles, and where the robot was when it opened (the stop point, a black cross). Below: the
commanded speed in (navigation) and out (the gate) over time, with the episode's start and end marked.
Without a recording (switched off, removed by the quota) the episode's navigation snapshot draws what it can.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from supervisor.recording.messages import HORIZON_COLOURS  # noqa: E402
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

    Returns what was drawn: ``{"path", "tracks": [ids], "forecasts": n, "source": "recording" | "snapshot"}``.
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
    if handles:
        top.legend(fontsize=8, loc="best")
    _draw_speeds(bottom, rec, t_open, t_end)
    fig.tight_layout()
    if isinstance(out, (str, Path)):
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100, format="png")
    plt.close(fig)
    return {"path": str(out) if isinstance(out, Path) else None, "source": source, **drawn}


def _draw_paths(top, row: dict, rec: Recording, t_open: float) -> list[int]:
    """The robot's path and where it was at the episode; every track's path, this episode's bold. Returns the
    track ids drawn."""
    if rec.odom:
        xs, ys = [o[1] for o in rec.odom], [o[2] for o in rec.odom]
        top.plot(xs, ys, "-", color="black", lw=2, label="robot path")
        stop = min(rec.odom, key=lambda o: abs(o[0] - t_open))
        top.plot(stop[1], stop[2], "kx", ms=14, mew=3, label=f"robot at the episode ({row.get('decision')})")
    paths: dict[int, list] = {}
    for f in rec.scenes:
        for tr in f.tracks:
            paths.setdefault(tr.id, []).append(tr.position)
    others_labelled = False
    for tid, pts in sorted(paths.items()):
        lw = 2.5 if tid == row.get("track_id") else 1.2
        label = f"track {tid} (this episode)" if lw > 2 else (None if others_labelled else "other tracks")
        others_labelled = others_labelled or lw <= 2
        top.plot([p[0] for p in pts], [p[1] for p in pts], "-", lw=lw, color="tab:orange" if lw > 2 else "0.5",
                 label=label)
        top.plot(pts[-1][0], pts[-1][1], "o", color="tab:orange" if lw > 2 else "0.5")
    return sorted(paths)


def _draw_forecasts(top, row: dict, rec: Recording, t_open: float) -> int:
    """The forecasts of the scene when the episode opened, with their uncertainty circles; returns how many."""
    scene = scene_at(rec, t_open)
    if scene is None:
        return 0
    n = 0
    for fc in scene.forecasts:
        for k, p in enumerate(p for p in fc.predictions if p.horizon_s > 0):
            rgb = HORIZON_COLOURS[min(k, len(HORIZON_COLOURS) - 1)]
            top.plot(p.position[0], p.position[1], "o", color=rgb, ms=7,
                     label=f"forecast {p.horizon_s:g} s" if fc.track_id == row.get("track_id") else None)
            top.add_patch(Circle(p.position, max(p.sigma_m, 0.05), fill=False, color=rgb, lw=0.8))
            top.plot(p.robot_position[0], p.robot_position[1], "s", color=rgb, ms=4, mfc="none")
            n += 1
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

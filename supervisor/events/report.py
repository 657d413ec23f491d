"""Plain-text views of the event log for the terminal: DeepSpatial's Table II and a one-line-per-event list."""
from __future__ import annotations

import datetime
from typing import Optional, Sequence

from supervisor.events.schema import SUMMARY_FIELDS

_HEAD = ("predicted (m)", "actual (m)", "robot (m/s)", "object (m/s)")


def _f(v: Optional[float]) -> str:
    return "-" if v is None else f"{v:.3f}"


def iso(stamp_s: Optional[float]) -> str:
    """Epoch seconds as ISO 8601 UTC with milliseconds (human output; JSON keeps the epoch number)."""
    if stamp_s is None:
        return "-"
    return datetime.datetime.fromtimestamp(stamp_s, datetime.timezone.utc).isoformat(timespec="milliseconds")


def format_summary(rows: Sequence[dict]) -> str:
    """Table II: per horizon, the count and mean / min / max of the four quantities."""
    if not rows:
        return "no collision episodes"
    total = sum(r["count"] for r in rows)
    lines = [f"{total} predicted-collision episode(s)",
             f"{'horizon (s)':>11} {'count':>6} {'':>5} " + " ".join(f"{h:>13}" for h in _HEAD)]
    for r in rows:
        for i, stat in enumerate(("mean", "min", "max")):
            left = f"{r['horizon_s']:>11g} {r['count']:>6}" if i == 0 else " " * 18
            lines.append(f"{left} {stat:>5} " + " ".join(f"{_f(r[f][stat]):>13}" for f in SUMMARY_FIELDS))
    return "\n".join(lines)


def format_list(rows: Sequence[dict]) -> str:
    if not rows:
        return "no events"
    lines = []
    for r in rows:
        if r["kind"] == "collision":
            what = (f"track {r['track_id']} ({r['class_name']}) at {r['horizon_s']:g} s: predicted "
                    f"{_f(r['predicted_distance_m'])} m, actual {_f(r['actual_distance_m'])} m, "
                    f"{r['decision']}{' [snapshot]' if r['has_snapshot'] else ''}"
                    f"{' [recording]' if r.get('recording') else ''}{' [open]' if r['open'] else ''}")
        else:
            what = r["reason"] or ""
        lines.append(f"{r['id']:>6} {iso(r['start_s'])} {r['kind']:<10} {what}")
    return "\n".join(lines)

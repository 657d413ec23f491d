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


#: Stamps below this (2001-09-09) are a simulated clock's seconds from its start, not the epoch.
SIMULATED_BEFORE_S = 1e9


def when(stamp_s: Optional[float]) -> str:
    """A stamp for people: ISO 8601 UTC, or ``t+12.345 s`` on a simulated clock (never 1970-01-01)."""
    if stamp_s is None:
        return "-"
    return f"t+{stamp_s:.3f} s" if abs(stamp_s) < SIMULATED_BEFORE_S else iso(stamp_s)


def _what(r: dict) -> str:
    if r["kind"] != "collision":
        return r["reason"] or ""
    return (f"track {r['track_id']} ({r['class_name']}) at {r['horizon_s']:g} s: predicted "
            f"{_f(r['predicted_distance_m'])} m, actual {_f(r['actual_distance_m'])} m, "
            f"{r['decision']}{' [snapshot]' if r['has_snapshot'] else ''}"
            f"{' [recording]' if r.get('recording') else ''}{' [open]' if r['open'] else ''}")


def format_list(rows: Sequence[dict]) -> str:
    if not rows:
        return "no events"
    stamps = [when(r["start_s"]) for r in rows]
    width = max(len("start"), *(len(t) for t in stamps))
    lines = [f"{'id':>6} {'start':<{width}} {'kind':<10} what"]
    lines += [f"{r['id']:>6} {t:<{width}} {r['kind']:<10} {_what(r)}" for r, t in zip(rows, stamps)]
    return "\n".join(lines)


def _abridged(value, depth: int = 0) -> str:
    """A snapshot entry in one line: lists by their length and first/last item, numbers to 3 decimals."""
    if isinstance(value, float):
        return f"{value:.3f}".rstrip("0").rstrip(".")
    if isinstance(value, list):
        if len(value) <= 3 or depth:
            return "[" + ", ".join(_abridged(v, depth + 1) for v in value[:3]) + (", ..." if len(value) > 3 else "") + "]"
        return f"{len(value)} items, first {_abridged(value[0], 1)}, last {_abridged(value[-1], 1)}"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_abridged(v, depth + 1)}" for k, v in list(value.items())[:6]) + \
            (", ..." if len(value) > 6 else "") + "}"
    return str(value)


def format_event(row: dict) -> str:
    """One event as a titled summary that fits a screen; the snapshot abridged (``--format json``: all of it)."""
    title = f"event {row['id']}: {row['kind']}" + (" (open)" if row.get("open") else "")
    lines = [title, "=" * len(title), f"{'start':<22} {when(row['start_s'])}", f"{'end':<22} {when(row.get('end_s'))}"]
    fields = ("decision", "state", "reason", "horizon_s", "track_id", "class_name", "alive", "predicted_distance_m",
              "actual_distance_m", "robot_speed_mps", "object_speed_mps", "object_heading_rad", "recording")
    for k in fields:
        if row.get(k) is not None:
            lines.append(f"{k:<22} {_abridged(row[k])}")
    for k, v in (row.get("detail") or {}).items():
        lines.append(f"{'detail.' + k:<22} {_abridged(v)}")
    snap = row.get("snapshot") or {}
    if snap:
        lines.append("snapshot (abridged; --format json has it whole):")
        lines += [f"  {k:<20} {_abridged(v)}"[:160] for k, v in snap.items()]
    return "\n".join(lines)

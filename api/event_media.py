"""The event page's media: an episode's picture (``events plot``) and its recorded camera frames.

Read from the episode's MCAP recording on demand (a worker thread of the API, never the gate); an event
without one, or whose file the quota has removed, answers 404 with the reason; so does one whose path does
not lie under the recordings folder (``supervisor.recording.reading.recording_path``).
"""
from __future__ import annotations

import io
from typing import Optional

from supervisor.recording.plot import plot_episode
from supervisor.recording.reading import Recording, RecordingError, read_recording


class NoMedia(LookupError):
    """No such event, not an episode, or no recording: the text says which."""


def _episode(history, event_id: int) -> dict:
    row = history.get(event_id)
    if row is None:
        raise NoMedia(f"no event with id {event_id}")
    if row["kind"] != "collision":
        raise NoMedia(f"event {event_id} is a {row['kind']} event, not a collision episode")
    return row


def _recording(history, row: dict, frames: bool) -> Optional[Recording]:
    if not row.get("recording"):
        return None
    root = getattr(history, "recordings_dir", None)
    if root is None:
        return None  # a store that cannot say where its recordings are serves none
    try:
        return read_recording(row["recording"], frames=frames, root=root)
    except RecordingError:
        return None


def plot_png(history, event_id: int) -> bytes:
    """The episode's picture (from its recording, else from its navigation snapshot)."""
    row = _episode(history, event_id)
    buf = io.BytesIO()
    plot_episode(row, _recording(history, row, frames=False), buf)
    return buf.getvalue()


def frame_list(history, event_id: int) -> dict:
    row = _episode(history, event_id)
    rec = _recording(history, row, frames=True)
    items = [] if rec is None else [{"index": i, "stamp_s": t, "offset_s": t - row["start_s"]}
                                    for i, (t, _) in enumerate(rec.frames)]
    return {"recording": row.get("recording"), "available": rec is not None, "items": items}


def frame_jpeg(history, event_id: int, index: int) -> bytes:
    row = _episode(history, event_id)
    rec = _recording(history, row, frames=True)
    if rec is None:
        raise NoMedia(f"event {event_id} has no recording on disk")
    if not 0 <= index < len(rec.frames):
        raise NoMedia(f"event {event_id} has {len(rec.frames)} recorded frame(s); no frame {index}")
    return rec.frames[index][1]

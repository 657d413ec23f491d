"""The event page's media: an episode's picture (``events plot``) and its recorded camera frames.

Read from the episode's MCAP recording on demand (a worker thread of the API, never the gate; pictures are
drawn in a child process, ``api.plot_worker``); an event
without one, or whose file the quota has removed, answers 404 with the reason; so does one whose path does
not lie under the recordings folder (``supervisor.recording.reading.recording_path``). Each recording is read once
per version of its file (path, mtime, size): the plot's data and the frames' index stay in a bounded LRU,
so a page view costs one read, not one per frame; a frame is then served from memory (a recording's JPEGs
are kept while they are small: 2 Hz at 320 px is tens of kB a frame) or else read by one seek
(``read_frame``). The costly
work (a full read, a plot: 0.2-0.5 s of CPU) runs behind a small semaphore; past it the caller is told to
come back (``Busy``: 503 with Retry-After) instead of queueing threads.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import anyio

from api.plot_worker import PlotWorker

if TYPE_CHECKING:  # matplotlib and rosbags load on the first media request, not when the API process starts
    from supervisor.recording.reading import Recording

#: Costly media jobs at once (the API process has a core at most; more would only queue on the GIL).
MEDIA_WORKERS = 2
#: Media requests in threads at once (frames are cheap; pictures and full reads also take a ``workers`` permit).
MEDIA_THREADS = 4
#: Recordings (plot data + frame index, no JPEGs: tens of kB each) and pictures (~100 kB each) kept.
CACHED_RECORDINGS = 32
CACHED_PLOTS = 32
#: A recording's JPEGs stay in memory up to this; all recordings' together up to FRAME_BYTES_TOTAL.
FRAME_BYTES_PER_RECORDING = 8 << 20
FRAME_BYTES_TOTAL = 32 << 20
#: Seconds a client is asked to wait when the media workers are busy.
RETRY_AFTER_S = 1


class NoMedia(LookupError):
    """No such event, not an episode, or no recording: the text says which."""


class Busy(RuntimeError):
    """All media workers are busy: come back after ``RETRY_AFTER_S``."""


def _episode(history, event_id: int) -> dict:
    row = history.get(event_id)
    if row is None:
        raise NoMedia(f"no event with id {event_id}")
    if row["kind"] != "collision":
        raise NoMedia(f"event {event_id} is a {row['kind']} event, not a collision episode")
    return row


def _recording_path(history, row: dict) -> Optional[Path]:
    """The episode's recording file, resolved under the log's recordings folder; None when it has none, when
    the log cannot say where its recordings are, or when the row names a file outside that folder."""
    root = getattr(history, "recordings_dir", None)
    if not row.get("recording") or root is None:
        return None
    from supervisor.recording.reading import RecordingError, recording_path

    try:
        return recording_path(row["recording"], root)
    except RecordingError:
        return None


def _file_key(path: Optional[Path]) -> Optional[tuple]:
    """(path, mtime, size): a rewritten or replaced file is a new key. None when the file is not there."""
    if path is None:
        return None
    try:
        st = path.stat()
    except OSError:
        return None
    return (str(path), st.st_mtime_ns, st.st_size)


def _frame_bytes(rec: Optional[Recording]) -> int:
    return 0 if rec is None else sum(len(jpeg) for _, jpeg in rec.frames)


class _Lru(OrderedDict):
    """At most ``size`` entries and ``budget`` of their ``weigh`` together; the least recently used go first."""

    def __init__(self, size: int, weigh=lambda value: 0, budget: float = float("inf")) -> None:
        super().__init__()
        self.size, self.weigh, self.budget, self.weight = size, weigh, budget, 0

    def hit(self, key):
        self.move_to_end(key)
        return self[key]

    def put(self, key, value) -> None:
        if key in self:
            self.weight -= self.weigh(self.pop(key))
        self[key] = value
        self.weight += self.weigh(value)
        while len(self) > 1 and (len(self) > self.size or self.weight > self.budget):
            self.weight -= self.weigh(self.popitem(last=False)[1])


class MediaCache:
    """One per app: recordings read once per file version, pictures drawn once per episode and version,
    the costly work behind ``workers`` permits. ``reads`` and ``plots`` count the work done (hits do none)."""

    def __init__(self, workers: int = MEDIA_WORKERS, recordings: int = CACHED_RECORDINGS,
                 plots: int = CACHED_PLOTS) -> None:
        self.workers = threading.BoundedSemaphore(workers)
        # threads serving media requests at once: each holds the GIL in turn with the event loop, so 40 of them
        # (the default pool) made /health wait seconds behind 48 picture clients; queued requests cost no thread
        self.threads = anyio.CapacityLimiter(MEDIA_THREADS)
        self.plotter = PlotWorker()   # pictures drawn in a child process (api/plot_worker.py)
        self._recordings = _Lru(recordings, _frame_bytes, FRAME_BYTES_TOTAL)
        self._plots = _Lru(plots)
        self._lock = threading.Lock()
        self._building: dict[tuple, threading.Lock] = {}
        self.reads = self.plots = self.frame_reads = 0

    def close(self) -> None:
        self.plotter.close()

    def _costly(self, job):
        if not self.workers.acquire(blocking=False):
            raise Busy(f"media workers busy ({MEDIA_WORKERS} at once): retry in {RETRY_AFTER_S} s")
        try:
            return job()
        finally:
            self.workers.release()

    def _once(self, cache: _Lru, key: tuple, job):
        """``cache[key]``, computed by one caller while the others for the same key wait for it."""
        with self._lock:
            if key in cache:
                return cache.hit(key)
            building = self._building.setdefault(key, threading.Lock())
        with building:
            with self._lock:
                if key in cache:
                    return cache.hit(key)
            try:
                value = self._costly(job)
                with self._lock:
                    cache.put(key, value)
            finally:
                with self._lock:
                    self._building.pop(key, None)
            return value

    def recording(self, history, row: dict) -> tuple[Optional[Recording], Optional[tuple]]:
        """The episode's recording (None: no file, or unreadable) and its file key; its JPEGs with it when
        they are small, else only their index."""
        path = _recording_path(history, row)
        key = _file_key(path)
        if key is None:
            return None, None

        def read() -> Optional[Recording]:
            from supervisor.recording.reading import RecordingError, read_recording

            with self._lock:
                self.reads += 1
            try:
                rec = read_recording(path, frames=True)  # the same one pass over the file either way
            except RecordingError:
                return None  # kept as None: a corrupt file is not re-read on every request
            if _frame_bytes(rec) > FRAME_BYTES_PER_RECORDING:
                rec.frames = []  # served by seeking instead
            return rec

        return self._once(self._recordings, key, read), key

    def plot_png(self, history, event_id: int) -> bytes:
        """The episode's picture (from its recording, else from its navigation snapshot)."""
        row = _episode(history, event_id)
        rec, key = self.recording(history, row)

        def draw() -> bytes:
            with self._lock:
                self.plots += 1
            return self.plotter.draw(row, key[0] if rec is not None else None)

        # the row's end moves while the episode is open; the picture with it
        return self._once(self._plots, ("plot", event_id, row.get("end_s"), key if rec is not None else None), draw)

    def frame_list(self, history, event_id: int) -> dict:
        row = _episode(history, event_id)
        rec, _ = self.recording(history, row)
        items = [] if rec is None else [{"index": i, "stamp_s": t_ns * 1e-9, "offset_s": t_ns * 1e-9 - row["start_s"],
                                         "camera": rec.frame_cameras[i] if i < len(rec.frame_cameras) else None}
                                        for i, t_ns in enumerate(rec.frame_log_ns)]
        return {"recording": row.get("recording"), "available": rec is not None, "items": items}

    def frame_jpeg(self, history, event_id: int, index: int) -> bytes:
        """One recorded frame: from memory, or read through the index (one chunk of the file, not all of it)."""
        row = _episode(history, event_id)
        rec, _ = self.recording(history, row)
        if rec is None:
            raise NoMedia(f"event {event_id} has no recording on disk")
        if not 0 <= index < len(rec.frame_log_ns):
            raise NoMedia(f"event {event_id} has {len(rec.frame_log_ns)} recorded frame(s); no frame {index}")
        if rec.frames:
            return rec.frames[index][1]
        from supervisor.recording.reading import RecordingError, read_frame

        with self._lock:
            self.frame_reads += 1
        try:
            return read_frame(rec.path, rec.frame_topics[index], rec.frame_log_ns[index])
        except RecordingError as err:
            raise NoMedia(f"event {event_id}: {err}") from None

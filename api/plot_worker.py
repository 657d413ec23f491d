"""Episode pictures drawn in a child process, so that matplotlib never holds the API's interpreter lock.

A picture costs 0.2-0.5 s of CPU, much of it in C code that keeps the GIL: drawn on one of the API's worker
threads, it holds up the event loop, and with 48 clients asking for pictures `/health` took over a second
(benchmarks/api_abuse.py, plots phase). A child process of its own (spawned, so it shares nothing with the
parent's threads) draws instead; the thread that asked only waits on a pipe. The child starts after the first
picture and imports matplotlib there (a second or two on a busy machine): until it is ready, pictures are
drawn in the thread as before, so the first page view is not slower. A child that dies is replaced on the next
picture; one that does not answer within ``DRAW_TIMEOUT_S`` is given up and the picture drawn in the thread.
"""
from __future__ import annotations

import io
import logging
import multiprocessing as mp
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Optional

log = logging.getLogger(__name__)

#: Seconds a picture may take in the child before the thread draws it itself.
DRAW_TIMEOUT_S = 30.0


def _quiet_child() -> None:
    """Ctrl-C is the parent's to handle. (The child ends with the parent: its task pipe closes.)"""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _warm() -> bool:
    import supervisor.recording.plot  # noqa: F401 - matplotlib and the drawing code, loaded once

    return True


def draw_png(row: dict, recording: Optional[str]) -> bytes:
    """Episode ``row``'s picture as PNG bytes, from the recording file at ``recording`` (None or unreadable:
    from the row's snapshot). Runs in the child, or in the caller's thread."""
    from supervisor.recording.plot import plot_episode
    from supervisor.recording.reading import RecordingError, read_recording

    rec = None
    if recording is not None:
        try:
            rec = read_recording(Path(recording), frames=False)
        except RecordingError:
            rec = None
    buf = io.BytesIO()
    plot_episode(row, rec, buf)
    return buf.getvalue()


class PlotWorker:
    """``draw(row, recording_path) -> PNG bytes``, in the child once it is ready; ``close()`` ends it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pool: Optional[ProcessPoolExecutor] = None
        self._ready: Optional[Future] = None
        self.in_child = self.in_thread = 0   # pictures drawn each way

    def _child(self) -> Optional[ProcessPoolExecutor]:
        """The child's pool when it is ready; else None (it is started after the first picture)."""
        with self._lock:
            if self._pool is None:
                return None
            ready = self._ready.done() and self._ready.exception() is None
            if self._ready.done() and not ready:
                self._drop_locked()
            return self._pool if ready else None

    def _drop_locked(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._ready = None

    def draw(self, row: dict, recording: Optional[Path]) -> bytes:
        pool = self._child()
        path = None if recording is None else str(recording)
        if pool is not None:
            try:
                png = pool.submit(draw_png, row, path).result(timeout=DRAW_TIMEOUT_S)
                self.in_child += 1
                return png
            except (BrokenProcessPool, FutureTimeout, RuntimeError) as err:   # RuntimeError: shut down meanwhile
                log.warning("the plot process failed (%s: %s); drawing in the API process, a new one next time",
                            type(err).__name__, err)
                with self._lock:
                    self._drop_locked()
        png = draw_png(row, path)
        self.in_thread += 1
        self._start_child()
        return png

    def _start_child(self) -> None:
        """After a picture drawn here, not before: starting it beside the first picture (two matplotlib imports
        on two busy cores) made that one take several times longer."""
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=_quiet_child)
                self._ready = self._pool.submit(_warm)

    def close(self) -> None:
        with self._lock:
            self._drop_locked()

"""The live stream (status + tracks as server-sent events at a bounded rate) and the other long responses.

Each message is one JSON snapshot (``event: snapshot``). The loop ends as soon as the client goes away
or the server starts shutting down (``stopping`` is set by ApiServer.stop before uvicorn exits), so an
open dashboard never holds a shutdown hostage. ``Slots`` bounds how many such responses run at once;
``pulled`` feeds a blocking iterator (an export) to the client one chunk at a time.
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from typing import AsyncIterator, Callable, Iterator, Optional

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request

from perception.codec import json_safe


class Slot:
    """One granted place in a ``Slots``; ``release`` is idempotent (the response's end and its background
    task both call it, whichever runs)."""

    def __init__(self, owner: "Slots") -> None:
        self._owner, self._held = owner, True

    def release(self) -> None:
        with self._owner._lock:
            if self._held:
                self._held = False
                self._owner.open -= 1


class Slots:
    """At most ``limit`` long responses at once. The check and the count are one step (``take``): counted
    when the stream first ran, 40 simultaneous requests got 28 streams under a cap of 16."""

    def __init__(self, limit: int) -> None:
        self.limit, self.open = int(limit), 0
        self._lock = threading.Lock()

    def take(self) -> Optional[Slot]:
        with self._lock:
            if self.open >= self.limit:
                return None
            self.open += 1
        return Slot(self)


async def pulled(chunks: Iterator[str]) -> AsyncIterator[str]:
    """``chunks`` (a blocking, SQLite-backed iterator) pulled on the thread pool one chunk at a time, only
    once the client has taken the previous one: a client that stops reading holds one chunk, not the whole
    export, and one that goes away (Starlette cancels the response) leaves no thread reading on.

    Each EventReader call opens its own connection, so any pool thread may run the next page.
    """
    done = object()
    try:
        while True:
            chunk = await run_in_threadpool(next, chunks, done)
            if chunk is done:
                return
            yield chunk
    finally:
        try:
            chunks.close()  # type: ignore[attr-defined]
        except (AttributeError, ValueError):  # not a generator, or still running its last page: it ends there
            pass


def sse_message(event: str, data: dict, event_id: int) -> str:
    return f"id: {event_id}\nevent: {event}\ndata: {json.dumps(json_safe(data), separators=(',', ':'))}\n\n"


async def snapshot_stream(
    request: Request, snapshot: Callable[[], dict], rate_hz: float, stopping: threading.Event,
    max_messages: int | None = None, clock=time.monotonic, slot: Optional[Slot] = None,
) -> AsyncIterator[str]:
    """Yield one snapshot message per period (1 / rate_hz) until disconnect, shutdown or ``max_messages``;
    then give back ``slot`` (taken by the route before the response started)."""
    try:
        async for message in _messages(request, snapshot, rate_hz, stopping, max_messages, clock):
            yield message
    finally:
        if slot is not None:
            slot.release()


async def _messages(request, snapshot, rate_hz, stopping, max_messages, clock) -> AsyncIterator[str]:
    period_s = 1.0 / float(rate_hz)
    yield f"retry: {int(max(1000, 2000 * period_s))}\n\n"
    sent = 0
    next_due = clock()
    while not stopping.is_set() and not await request.is_disconnected():
        data = await run_in_threadpool(snapshot)
        sent += 1
        yield sse_message("snapshot", data, sent)
        if max_messages is not None and sent >= max_messages:
            return
        next_due += period_s
        # Wait in short slices so a shutdown or a disconnect ends the stream promptly.
        while not stopping.is_set():
            wait_s = next_due - clock()
            if wait_s <= 0:
                break
            await asyncio.sleep(min(wait_s, 0.1))
        if next_due < clock() - period_s:  # fell behind (slow client): do not burst to catch up
            next_due = clock()

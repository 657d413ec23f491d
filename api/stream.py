"""The live stream: status + tracks as server-sent events at a bounded rate.

Each message is one JSON snapshot (``event: snapshot``). The loop ends as soon as the client goes away
or the server starts shutting down (``stopping`` is set by ApiServer.stop before uvicorn exits), so an
open dashboard never holds a shutdown hostage.
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from typing import AsyncIterator, Callable

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request

from api.sanitize import finite


def sse_message(event: str, data: dict, event_id: int) -> str:
    return f"id: {event_id}\nevent: {event}\ndata: {json.dumps(finite(data), separators=(',', ':'))}\n\n"


async def snapshot_stream(
    request: Request, snapshot: Callable[[], dict], rate_hz: float, stopping: threading.Event,
    max_messages: int | None = None, clock=time.monotonic, open_streams: list | None = None,
) -> AsyncIterator[str]:
    """Yield one snapshot message per period (1 / rate_hz) until disconnect, shutdown or ``max_messages``.

    ``open_streams`` (a one-element list) counts the streams alive, so shutdown and tests can see them end.
    """
    if open_streams is not None:
        open_streams[0] += 1
    try:
        async for message in _messages(request, snapshot, rate_hz, stopping, max_messages, clock):
            yield message
    finally:
        if open_streams is not None:
            open_streams[0] -= 1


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

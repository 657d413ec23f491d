"""``deepspatial fleet serve``: a robot's event API (``/api/v1/events``, summary, export, the event page's
plot and frames) over the whole fleet, with a ``robot`` filter, ``/api/v1/robots`` and the recordings.

Every route but ``/health`` wants the bearer token (``api.security``: the fleet's history is every robot's),
and the service refuses to start without one. It reads through a role that cannot write (checked at start)
on connections that are read-only besides; the database and the store are only read, on worker threads.
"""
from __future__ import annotations

import functools
import time
from typing import Any, Literal, Optional

import psycopg
import psycopg_pool
from fastapi import APIRouter, Depends, FastAPI, HTTPException, Path, Query, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from starlette.concurrency import run_in_threadpool

from api import schemas
from api.event_media import Busy, MediaCache, NoMedia, RETRY_AFTER_S
from api.stream import pulled
from api.security import require_token
from fleet import schema, store
from fleet.names import ROBOT_NAME, redact
from fleet.reader import FleetReader, MediaView

_ID = Path(ge=0, le=2**62)


class FleetServeError(RuntimeError):
    """The review service cannot start: one line naming the URL or the role and why."""


def open_reader(db_url: str, recordings_url: str, *, cache_dir: Optional[str] = None, allow_writer: bool = False,
                connect_timeout_s: float = 5.0) -> FleetReader:
    """Check the database (reachable, a fleet schema this build reads, a role that cannot write), open the
    read-only pool and the store."""
    try:
        with psycopg.connect(db_url, connect_timeout=int(connect_timeout_s), autocommit=True) as conn:
            schema.check(conn)
            writer = schema.can_write(conn)
            role = conn.execute("SELECT current_user").fetchone()[0]
    except psycopg.Error as err:
        first = str(err).strip().splitlines()
        raise FleetServeError(f"database {redact(db_url)} unreachable: {first[0] if first else err}") from None
    except RuntimeError as err:
        raise FleetServeError(f"database {redact(db_url)}: {err}") from None
    if writer and not allow_writer:
        raise FleetServeError(f"database role {role!r} can write to fleet.events; serve with a read-only role "
                              "(e.g. GRANT pg_read_all_data TO fleet_review), not the shipper's")
    try:
        recordings = store.open_store(recordings_url)
    except ValueError as err:
        raise FleetServeError(str(err)) from None
    pool = psycopg_pool.ConnectionPool(
        db_url, min_size=1, max_size=8, open=False, check=psycopg_pool.ConnectionPool.check_connection,
        kwargs={"autocommit": True, "connect_timeout": int(connect_timeout_s),
                "options": "-c default_transaction_read_only=on"}, name="fleet-review")
    pool.open(wait=True, timeout=connect_timeout_s * 2)
    return FleetReader(pool, recordings, cache_dir=cache_dir)


async def _filters(
    robot: Optional[str] = Query(None, pattern=ROBOT_NAME.pattern, description="one robot's events"),
    since_s: Optional[float] = Query(None, description="events at or after this time (s, epoch)"),
    until_s: Optional[float] = Query(None, description="events at or before this time (s)"),
    class_name: Optional[str] = Query(None, max_length=64),
    track_id: Optional[int] = Query(None, ge=0, le=2**62),
) -> dict[str, Any]:
    return {"robot": robot, "since_s": since_s, "until_s": until_s, "class_name": class_name, "track_id": track_id}


async def _list_filters(
    base: dict = Depends(_filters),
    kind: Optional[str] = Query(None, max_length=64),
    horizon_s: Optional[float] = Query(None, ge=0.0, le=60.0),
) -> dict[str, Any]:
    return {**base, "kind": kind, "horizon_s": horizon_s}


def build_router(reader: FleetReader) -> APIRouter:
    """The fleet's routes: the robot API's event routes (same shapes, ``robot`` added) and ``/robots``.

    Over 60 lines on purpose: one short handler per route, read as the fleet API's table of contents."""
    r = APIRouter(prefix="/api/v1", dependencies=[Depends(require_token)])
    media = MediaView(reader)
    media_cache = MediaCache()  # recordings read once per file version, pictures drawn once, as on a robot

    @r.get("/robots", tags=["fleet"])
    async def robots(since_s: Optional[float] = Query(None), until_s: Optional[float] = Query(None)):
        """Each robot: last seen, backlog, watermark and its collision episodes per 8 h shift (UTC)."""
        rows = await run_in_threadpool(functools.partial(reader.robots, since_s=since_s, until_s=until_s))
        now = time.time()
        for row in rows:
            row["last_seen_age_s"] = now - row["last_seen_s"]
        return {"items": rows}

    @r.get("/events", response_model=schemas.EventPage, tags=["events"])
    async def events(filters: dict = Depends(_list_filters),
                     cursor: Optional[int] = Query(None, ge=0, le=2**62), limit: int = Query(100, ge=1, le=1000)):
        """The fleet's events in ascending fleet id, filtered, one page at a time."""
        rows = await run_in_threadpool(functools.partial(reader.query, **filters, after_id=cursor, limit=limit + 1))
        more = len(rows) > limit
        rows = rows[:limit]
        return {"items": rows, "next_cursor": rows[-1]["id"] if more else None}

    @r.get("/events/summary", response_model=schemas.SummaryOut, tags=["events"])
    async def summary(filters: dict = Depends(_filters)):
        """DeepSpatial Table II over the fleet, or one robot's with ``robot=``."""
        return {"rows": await run_in_threadpool(functools.partial(reader.summary, **filters))}

    @r.get("/events/export", tags=["events"], response_class=StreamingResponse)
    def export(filters: dict = Depends(_list_filters), format: Literal["csv", "json"] = Query("csv")):
        """The filtered events as a CSV or JSON download, streamed (each row with robot and local id)."""
        chunks = reader.export(format, **filters)
        media_type = "text/csv; charset=utf-8" if format == "csv" else "application/json"
        return StreamingResponse(pulled(chunks), media_type=media_type, headers={
            "Content-Disposition": f'attachment; filename="deepspatial_fleet_events.{format}"'})

    @r.get("/events/{event_id}", response_model=schemas.EventDetailOut, tags=["events"])
    async def event(event_id: int = _ID):
        row = await run_in_threadpool(reader.get, event_id)
        if row is None:
            raise HTTPException(status_code=404, detail=f"no event with id {event_id}")
        return row

    @r.get("/events/{event_id}/recording", tags=["events"], response_class=Response)
    async def recording(event_id: int = _ID):
        """The episode's MCAP recording as the robot wrote it (byte for byte)."""
        row, data = await run_in_threadpool(reader.recording, event_id)
        if row is None:
            raise HTTPException(status_code=404, detail=f"no event with id {event_id}")
        if data is None:
            raise HTTPException(status_code=404, detail=f"event {event_id} has no stored recording "
                                                        f"({row.get('recording_status')})")
        name = row["recording"].rsplit("/", 1)[-1]
        return Response(data, media_type="application/octet-stream",
                        headers={"Content-Disposition": f'attachment; filename="{name}"'})

    async def _media(name: str, *args):
        try:
            return await run_in_threadpool(getattr(media_cache, name), media, *args)
        except NoMedia as err:
            raise HTTPException(status_code=404, detail=str(err)) from None
        except Busy as err:
            raise HTTPException(status_code=503, detail=str(err),
                                headers={"Retry-After": str(RETRY_AFTER_S)}) from None

    @r.get("/events/{event_id}/plot.png", tags=["events"], response_class=Response)
    async def event_plot(event_id: int = _ID):
        """The episode's picture, drawn from its recording fetched from the store."""
        return Response(await _media("plot_png", event_id), media_type="image/png")

    @r.get("/events/{event_id}/frames", response_model=schemas.FrameListOut, tags=["events"])
    async def event_frames(event_id: int = _ID):
        return await _media("frame_list", event_id)

    @r.get("/events/{event_id}/frames/{index}", tags=["events"], response_class=Response)
    async def event_frame(event_id: int = _ID, index: int = Path(ge=0, le=100_000)):
        return Response(await _media("frame_jpeg", event_id, index), media_type="image/jpeg")

    return r


def create_fleet_app(reader: FleetReader, token: str) -> FastAPI:
    """The review app; ``token`` is required (no anonymous reading of a fleet's history)."""
    from supervisor.version import package_version

    if not token:
        raise FleetServeError("fleet serve needs an API token (DEEPSPATIAL_API_TOKEN or --token-file)")
    app = FastAPI(title="DeepSpatial fleet review API", version=package_version(), docs_url=None, redoc_url=None)
    app.state.api_token = token

    @app.get("/api/v1/health", tags=["service"])
    async def health():
        return {"status": "ok", "version": package_version()}

    app.include_router(build_router(reader))

    @app.exception_handler(psycopg.OperationalError)
    @app.exception_handler(psycopg_pool.PoolTimeout)
    async def _db_down(request, err) -> JSONResponse:
        return JSONResponse(status_code=503, content={"detail": "fleet database unavailable"})

    @app.exception_handler(FileNotFoundError)
    async def _no_object(request, err) -> JSONResponse:
        return JSONResponse(status_code=404, content={"detail": "recording not in the store"})

    return app

"""The /api/v1 endpoints. Every handler reads a snapshot from the service or calls one of its methods;
none holds a lock or waits on the control path."""
from __future__ import annotations

import functools
import json
from typing import Any, Literal, Optional

import anyio.to_thread
from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool

from api import schemas
from api.handle import SNAPSHOT_STALE_S
from api.security import require_token
from api.stream import pulled, snapshot_stream
from perception.codec import json_safe
from supervisor.config import Config, ConfigError, ConfigRefused
from supervisor.status import Status, status_json
from supervisor.version import package_version

API_VERSION = "v1"

_AUTH_RESPONSES = {
    401: {"model": schemas.ErrorOut, "description": "missing or wrong bearer token"},
    403: {"model": schemas.ErrorOut, "description": "mutation disabled: no token configured"},
}
_LOG_RESPONSES = {503: {"model": schemas.ErrorOut, "description": "event log unavailable"}}
_BODY_RESPONSES = {
    413: {"model": schemas.ErrorOut, "description": "request body too large"},
    415: {"model": schemas.ErrorOut, "description": "request body is not JSON"},
}


def _service(request: Request):
    return request.app.state.service


def _split_errors(message: str) -> list[schemas.FieldError]:
    """ConfigError text is "key: reason; key: reason" (perception.params.explain): one entry per key."""
    out = []
    for part in message.split("; "):
        key, sep, reason = part.partition(": ")
        out.append(schemas.FieldError(field=key if sep else "<root>", message=reason if sep else part))
    return out


def _config_error(message: str, status_code: int = 422) -> JSONResponse:
    body = schemas.ConfigErrorOut(detail=message, errors=_split_errors(message))
    return JSONResponse(status_code=status_code, content=body.model_dump())


async def _filters(  # async: plain parsing, no reason to hop to the thread pool
    since_s: Optional[float] = Query(None, description="events at or after this time (s, event-log clock)"),
    until_s: Optional[float] = Query(None, description="events at or before this time (s)"),
    class_name: Optional[str] = Query(None, max_length=64),
    track_id: Optional[int] = Query(None, ge=0, le=2**62),
) -> dict[str, Any]:
    return {"since_s": since_s, "until_s": until_s, "class_name": class_name, "track_id": track_id}


async def _list_filters(
    base: dict = Depends(_filters),
    kind: Optional[str] = Query(None, max_length=64, description="collision, transition, fault, config, ..."),
    horizon_s: Optional[float] = Query(None, ge=0.0, le=60.0),
) -> dict[str, Any]:
    return {**base, "kind": kind, "horizon_s": horizon_s}


def _busy(detail: str) -> HTTPException:
    """503 with Retry-After: a bounded resource is in use; the client may come back shortly."""
    from api.event_media import RETRY_AFTER_S

    return HTTPException(status_code=503, detail=detail, headers={"Retry-After": str(RETRY_AFTER_S)})


def build_router() -> APIRouter:
    """The routes. Those that read memory only (status, tracks, config, health, metrics) are ``async``: run
    on the event loop, with no hop through the thread pool and back (measured: half of /health's cost).
    Those that query the SQLite file send only the query to the pool, so a slow disk never holds the loop."""
    r = APIRouter(prefix=f"/api/{API_VERSION}")
    # /events/export and /events/summary before /events/{event_id}, which would take them for ids
    for add in (_service_routes, _scene_routes, _export_route, _event_routes, _media_routes, _config_routes):
        add(r)
    return r


def _service_routes(r: APIRouter) -> None:
    @r.get("/health", response_model=schemas.HealthOut, tags=["service"])
    async def health() -> schemas.HealthOut:
        """Liveness: the API answers."""
        return schemas.HealthOut(version=package_version())

    @r.get("/ready", response_model=schemas.ReadyOut, tags=["service"],
           responses={503: {"model": schemas.ReadyOut, "description": "not ready"}})
    async def ready(request: Request):
        """Readiness: inputs fresh, model loaded, event log writable (503 with the reasons otherwise)."""
        service = _service(request)
        out = readiness(service.status())
        return JSONResponse(status_code=200 if out.ready else 503, content=out.model_dump())

    @r.get("/status", response_model=schemas.StatusOut, tags=["service"])
    async def status(request: Request):
        """State and time in it, decision and reason, input ages and rates, egomotion, timings, log health."""
        return json_safe(status_json(_service(request).status()))

    @r.get("/metrics", tags=["service"], response_class=Response,
           responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"}})
    async def metrics(request: Request):
        """Prometheus metrics: state, decisions, latencies, input rates, event log, API requests."""
        return Response(generate_latest(request.app.state.registry), media_type=CONTENT_TYPE_LATEST)


def _scene_routes(r: APIRouter) -> None:
    @r.get("/tracks", response_model=list[schemas.TrackOut], tags=["scene"])
    async def tracks(request: Request):
        """Current tracks with their predictions at each horizon."""
        return _service(request).tracks()  # perception.codec's form: NaN/inf already null, no json_safe() check

    @r.get("/stream", tags=["scene"], response_class=StreamingResponse,
           responses={200: {"content": {"text/event-stream": {}}, "description": "server-sent events"},
                      503: {"model": schemas.ErrorOut, "description": "too many live streams"}})
    async def stream(request: Request, max_messages: Optional[int] = Query(None, ge=1, le=1_000_000)):
        """Live status + tracks (``event: snapshot``) at ``api.stream_hz``; ends on disconnect or shutdown."""
        service, state = _service(request), request.app.state
        slot = state.streams.take()  # each stream costs a snapshot per period: bound them
        if slot is None:
            raise _busy(f"too many live streams (max {state.streams.limit})")

        def snapshot() -> dict:
            return {"status": status_json(service.status()), "tracks": service.tracks()}

        return StreamingResponse(
            snapshot_stream(request, snapshot, state.settings.stream_hz, state.stopping, max_messages, slot=slot),
            media_type="text/event-stream", headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
            background=BackgroundTask(slot.release),  # also when the client left before the first message
        )


def _event_routes(r: APIRouter) -> None:
    @r.get("/events", response_model=schemas.EventPage, tags=["events"], responses=_LOG_RESPONSES)
    async def events(
        request: Request, filters: dict = Depends(_list_filters),
        cursor: Optional[int] = Query(None, ge=0, le=2**62, description="next_cursor of the previous page"),
        limit: int = Query(100, ge=1, le=1000),
    ):
        """Events in ascending id order, filtered, one page at a time."""
        rows = await run_in_threadpool(functools.partial(
            _service(request).history.query, **filters, after_id=cursor, limit=limit + 1))
        more = len(rows) > limit
        rows = rows[:limit]
        return json_safe({"items": rows, "next_cursor": rows[-1]["id"] if more else None})

    @r.get("/events/summary", response_model=schemas.SummaryOut, tags=["events"], responses=_LOG_RESPONSES)
    async def summary(request: Request, filters: dict = Depends(_filters)):
        """DeepSpatial Table II: per horizon, count and mean/min/max of distances and speeds."""
        rows = await run_in_threadpool(functools.partial(_service(request).history.summary, **filters))
        return json_safe({"rows": rows})

    @r.get("/events/{event_id}", response_model=schemas.EventDetailOut, tags=["events"],
           responses={404: {"model": schemas.ErrorOut, "description": "no such event"}, **_LOG_RESPONSES})
    async def event(request: Request, event_id: int = Path(ge=0, le=2**62)):
        """One event with its navigation snapshot."""
        row = await run_in_threadpool(_service(request).history.get, event_id)
        if row is None:
            raise HTTPException(status_code=404, detail=f"no event with id {event_id}")
        return json_safe(row)


#: Rows per page an export reads (each with its snapshot, tens to hundreds of kB): what one export holds.
EXPORT_PAGE_ROWS = 10


def _export_route(r: APIRouter) -> None:
    @r.get("/events/export", tags=["events"], response_class=StreamingResponse,
           responses={200: {"content": {"text/csv": {}, "application/json": {}},
                            "description": "the filtered events, streamed"},
                      503: {"model": schemas.ErrorOut, "description": "event log unavailable, or too many exports"}})
    async def export(
        request: Request, filters: dict = Depends(_list_filters),
        format: Literal["csv", "json"] = Query("csv"),
    ):
        """The filtered events as a CSV or JSON download, streamed (a page at a time, as fast as the client
        reads; a client that leaves ends it)."""
        slots = request.app.state.exports
        slot = slots.take()
        if slot is None:
            raise _busy(f"too many exports at once (max {slots.limit})")
        try:
            chunks = await run_in_threadpool(functools.partial(
                _service(request).history.export, format, **filters, page_rows=EXPORT_PAGE_ROWS))
        except BaseException:
            slot.release()
            raise
        media = "text/csv; charset=utf-8" if format == "csv" else "application/json"
        return StreamingResponse(
            pulled(chunks), media_type=media, background=BackgroundTask(slot.release),
            headers={"Content-Disposition": f'attachment; filename="deepspatial_events.{format}"'},
        )


_MEDIA_RESPONSES = {404: {"model": schemas.ErrorOut, "description": "no such episode, or no recording"},
                    503: {"model": schemas.ErrorOut, "description": "event log unavailable, or media workers busy "
                                                                    "(Retry-After)"}}


async def _media(request: Request, name: str, *args):
    """Run ``MediaCache.<name>(history, *args)`` on the pool: 404 for no media, 503 + Retry-After when busy."""
    from api.event_media import Busy, NoMedia

    media = request.app.state.media
    fn = getattr(media, name)
    try:  # at most media.threads requests in threads at once; the rest wait here, costing no thread
        return await anyio.to_thread.run_sync(functools.partial(fn, _service(request).history, *args),
                                              limiter=media.threads)
    except NoMedia as err:
        raise HTTPException(status_code=404, detail=str(err)) from None
    except Busy as err:
        raise _busy(str(err)) from None


def _media_routes(r: APIRouter) -> None:
    @r.get("/events/{event_id}/plot.png", tags=["events"], response_class=Response, responses={
        200: {"content": {"image/png": {}}, "description": "the episode's picture"}, **_MEDIA_RESPONSES})
    async def event_plot(request: Request, event_id: int = Path(ge=0, le=2**62)):
        """The episode from above (path, tracks, 1/3/5 s forecasts, stop point) and its speeds in and out."""
        return Response(await _media(request, "plot_png", event_id), media_type="image/png")

    @r.get("/events/{event_id}/frames", response_model=schemas.FrameListOut, tags=["events"],
           responses=_MEDIA_RESPONSES)
    async def event_frames(request: Request, event_id: int = Path(ge=0, le=2**62)):
        """The camera frames recorded around the episode (index, stamp, offset from its start)."""
        return json_safe(await _media(request, "frame_list", event_id))

    @r.get("/events/{event_id}/frames/{index}", tags=["events"], response_class=Response, responses={
        200: {"content": {"image/jpeg": {}}, "description": "one recorded frame"}, **_MEDIA_RESPONSES})
    async def event_frame(request: Request, event_id: int = Path(ge=0, le=2**62), index: int = Path(ge=0, le=100_000)):
        """One recorded camera frame (JPEG, downscaled as recorded)."""
        return Response(await _media(request, "frame_jpeg", event_id, index), media_type="image/jpeg")


def _config_routes(r: APIRouter) -> None:
    @r.get("/config", response_model=Config, tags=["config"])
    async def get_config(request: Request):
        """The configuration in force."""
        return _service(request).config()

    @r.patch(
        "/config", response_model=Config, tags=["config"], dependencies=[Depends(require_token)],
        responses={**_AUTH_RESPONSES, **_BODY_RESPONSES,
                   422: {"model": schemas.ConfigErrorOut, "description": "rejected; nothing changed"},
                   409: {"model": schemas.ConfigErrorOut, "description": "valid, but restart-only or weakening "
                                                                        "supervision; nothing changed"}},
        # The body is the Config schema itself: every key has a default, so any subset of it is a patch.
        openapi_extra={"requestBody": {"required": True, "description": "only the keys to change, nested as in "
                                       "GET /config, e.g. {\"collision\": {\"threshold_m\": 0.6}}",
                                       "content": {"application/json": {"schema": {
                                           "$ref": "#/components/schemas/Config"}}}}},
    )
    async def patch_config(request: Request):
        """Change part of the configuration atomically (validated by the one config model)."""
        raw = await request.body()
        try:
            patch = json.loads(raw or b"null")
        except (ValueError, UnicodeDecodeError) as err:
            return _config_error(f"<root>: body is not valid JSON: {err}")
        except RecursionError:  # [[[[... nested past the parser's depth: a 500 before this
            return _config_error("<root>: body is nested too deeply")
        if not isinstance(patch, dict):
            return _config_error("<root>: a config patch must be a JSON object")
        try:
            source = f"REST {request.client.host if request.client else 'unknown client'}"
            return await run_in_threadpool(_service(request).apply_config, patch, source)
        except ConfigRefused as err:
            return _config_error(str(err), 409)
        except ConfigError as err:
            return _config_error(str(err))

    @r.post("/supervisor/reset", response_model=schemas.ResetOut, tags=["supervisor"],
            dependencies=[Depends(require_token)], responses={**_AUTH_RESPONSES, **_BODY_RESPONSES})
    def reset(request: Request):
        """Clear a latched fault (reset=false when there was none)."""
        service = _service(request)
        cleared = bool(service.reset())
        return schemas.ResetOut(reset=cleared, state=service.status().state)


def readiness(status: Status) -> schemas.ReadyOut:
    """Ready = inputs fresh (camera and odometry younger than their watchdog timeouts), the model loaded
    (perception has delivered a frame), the event log writable and, when served from its own process, the
    supervisor still pushing snapshots. All read from the status snapshot."""
    camera = status.inputs.get("camera")
    checks = {"inputs_fresh": bool(status.inputs_fresh), "model_loaded": bool(camera is not None and camera.count),
              "log_writable": bool(status.events.get("writable"))}
    if status.snapshot_age_s is not None:  # served from its own process (api/child.py): is the supervisor pushing?
        checks["supervisor_answering"] = status.snapshot_age_s <= SNAPSHOT_STALE_S
    reasons = [name for name, ok in checks.items() if not ok]
    return schemas.ReadyOut(ready=not reasons, checks=checks, reasons=reasons)

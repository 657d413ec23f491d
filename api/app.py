"""`create_app(service, settings, token)`: the FastAPI app, built per call (no import-time singleton).

Layers, outermost first: CORS (only the configured origins), request metrics, the body limit (413/415),
then the /api/v1 routes and the dashboard's static files at /.
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import Optional

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from api.event_media import MediaCache
from api.metrics import HttpMetricsMiddleware, build_registry
from api.routes import build_router
from api.security import BodyLimitMiddleware
from api.stream import Slots
from api.handle import SupervisorHandle
from supervisor.config import ApiSettings
from supervisor.events.schema import EventLogError
from supervisor.version import package_version

STATIC_DIR = Path(__file__).resolve().parent / "static"
#: Live streams served at once (a dashboard holds one; each costs a snapshot per 1/stream_hz).
MAX_STREAMS = 16
#: Exports streamed at once (each holds a page of rows and a connection's send buffer).
MAX_EXPORTS = 8


def create_app(service: SupervisorHandle, settings: ApiSettings, token: Optional[str]) -> FastAPI:
    """Build the API over ``service``. ``token`` None disables the mutating endpoints (403)."""
    if "*" in settings.cors_origins:  # ApiSettings already refuses it; a hand-built model must not slip by
        raise ValueError("api.cors_origins: wildcard CORS origin is not allowed")
    app = FastAPI(
        title="DeepSpatial supervisor API", version=package_version(),
        description="Status, tracks, events and live configuration of the DeepSpatial safety supervisor.",
        docs_url=None, redoc_url=None,
    )
    _offline_docs(app)
    app.state.service = service
    app.state.settings = settings
    app.state.api_token = token or None
    app.state.stopping = threading.Event()  # set by ApiServer.stop(): live streams end before uvicorn exits
    app.state.streams = Slots(MAX_STREAMS)  # live SSE streams (api/stream.py)
    app.state.exports = Slots(MAX_EXPORTS)
    app.state.media = MediaCache()  # plots and frame indexes, per recording (api/event_media.py)
    app.state.registry, http_metrics = build_registry(service)

    app.include_router(build_router())

    @app.exception_handler(EventLogError)
    async def _log_unavailable(request, err: EventLogError) -> JSONResponse:
        # The control path keeps gating without its log; the API says so instead of failing with a 500.
        return JSONResponse(status_code=503, content={"detail": f"event log unavailable: {err}"})

    @app.get("/", include_in_schema=False)
    def dashboard() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    app.add_middleware(BodyLimitMiddleware, max_body_bytes=settings.max_body_bytes)
    app.add_middleware(HttpMetricsMiddleware, metrics=http_metrics)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=list(settings.cors_origins), allow_methods=["GET", "PATCH", "POST"],
            allow_headers=["Authorization", "Content-Type"], allow_credentials=False,
        )
    return app


def _offline_docs(app: FastAPI) -> None:
    """Swagger UI at /docs and ReDoc at /redoc from files shipped in a wheel (fastapi-offline), not a CDN:
    a robot's network is often offline."""
    from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html

    try:
        import fastapi_offline
    except ImportError:  # docs from the CDN rather than none
        fastapi_offline = None
    if fastapi_offline is None:
        js, css, redoc = None, None, None
    else:
        app.mount("/docs-static", StaticFiles(directory=Path(fastapi_offline.__file__).parent / "static"),
                  name="docs-static")
        js, css, redoc = "/docs-static/swagger-ui-bundle.js", "/docs-static/swagger-ui.css", "/docs-static/redoc.standalone.js"
    assets = {} if js is None else {"swagger_js_url": js, "swagger_css_url": css,
                                     "swagger_favicon_url": "/docs-static/favicon.png"}

    @app.get("/docs", include_in_schema=False)
    def swagger_ui():
        return get_swagger_ui_html(openapi_url=app.openapi_url, title=f"{app.title} - docs",
                                   oauth2_redirect_url="/docs/oauth2-redirect", **assets)

    @app.get("/docs/oauth2-redirect", include_in_schema=False)
    def swagger_redirect():
        return get_swagger_ui_oauth2_redirect_html()

    @app.get("/redoc", include_in_schema=False)
    def redoc_ui():
        extra = {} if redoc is None else {"redoc_js_url": redoc, "redoc_favicon_url": "/docs-static/favicon.png"}
        return get_redoc_html(openapi_url=app.openapi_url, title=f"{app.title} - ReDoc", with_google_fonts=False,
                              **extra)

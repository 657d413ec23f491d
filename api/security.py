"""The API's guards: the bearer token for mutating endpoints and the request-body limits.

Mutation is off unless a token is configured (env ``DEEPSPATIAL_API_TOKEN`` or ``api.token_file``): a robot's
safety thresholds must not be changeable by anything that can reach the port. The token is compared in
constant time and never logged or echoed.
"""
from __future__ import annotations

import hmac
import json
import os
from pathlib import Path
from typing import Mapping, Optional

from fastapi import HTTPException, Request

from supervisor.config import ApiSettings, ConfigError

TOKEN_ENV = "DEEPSPATIAL_API_TOKEN"
NO_TOKEN_MESSAGE = (
    "mutating endpoints are disabled: no API token is configured "
    f"(set {TOKEN_ENV} or api.token_file and restart)"
)


#: Shortest token a token file may hold (bytes): shorter is guessable by anyone who can reach the port.
MIN_TOKEN_BYTES = 16


def resolve_token(settings: ApiSettings, environ: Mapping[str, str] = os.environ) -> Optional[str]:
    """The configured token: the environment first, then ``settings.token_file``; None = mutation disabled.

    A token file that is named but unreadable, empty, shorter than MIN_TOKEN_BYTES, or that group or others
    may access (as ssh refuses such a key) is a start-up error with a one-line reason, not a silent "disabled".
    """
    value = environ.get(TOKEN_ENV, "").strip()
    if value:
        return value
    if settings.token_file is None:
        return None
    path = Path(settings.token_file).expanduser()
    try:
        with open(path, "rb") as f:
            mode = os.fstat(f.fileno()).st_mode
            raw = f.read(65536)
    except OSError as err:
        raise ConfigError(f"api.token_file: cannot read {path}: {err.strerror}") from None
    if mode & 0o077:
        raise ConfigError(f"api.token_file: {path} is accessible by group or others (mode {mode & 0o777:04o}); "
                          f"chmod 600 it")
    try:
        value = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise ConfigError(f"api.token_file: {path} is not UTF-8 text") from None
    if not value:
        raise ConfigError(f"api.token_file: {path} is empty")
    if len(value.encode("utf-8")) < MIN_TOKEN_BYTES:
        raise ConfigError(f"api.token_file: {path} holds a token shorter than {MIN_TOKEN_BYTES} bytes")
    return value


def require_token(request: Request) -> None:
    """FastAPI dependency for mutating routes: 403 when mutation is disabled, 401 on a missing/wrong token."""
    expected: Optional[str] = request.app.state.api_token
    if expected is None:
        raise HTTPException(status_code=403, detail=NO_TOKEN_MESSAGE)
    scheme, _, presented = request.headers.get("authorization", "").partition(" ")
    presented = presented.strip()
    if scheme.lower() != "bearer" or not presented:
        raise HTTPException(
            status_code=401, detail="missing bearer token (Authorization: Bearer <token>)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not hmac.compare_digest(presented.encode("utf-8"), expected.encode("utf-8")):
        raise HTTPException(status_code=401, detail="invalid bearer token", headers={"WWW-Authenticate": "Bearer"})


class BodyLimitMiddleware:
    """ASGI middleware: a body larger than ``max_body_bytes`` gets 413, a non-JSON body gets 415.

    The size is enforced on the bytes actually received, so a chunked body without Content-Length is
    cut off as soon as it passes the limit; the accepted body is then replayed to the app.
    """

    def __init__(self, app, max_body_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = int(max_body_bytes)

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        length = headers.get("content-length")
        chunked = "transfer-encoding" in headers
        if length is None and not chunked:
            await self.app(scope, receive, send)
            return
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                await _reply(send, 400, "invalid Content-Length")
                return
            if declared > self.max_body_bytes:
                await _reply(send, 413, f"request body over {self.max_body_bytes} bytes")
                return
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            if len(body) > self.max_body_bytes:
                await _reply(send, 413, f"request body over {self.max_body_bytes} bytes")
                return
            if not message.get("more_body", False):
                break
        if body:
            ctype = headers.get("content-type", "").split(";")[0].strip().lower()
            if ctype != "application/json" and not ctype.endswith("+json"):
                await _reply(send, 415, "request body must be application/json")
                return

        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


async def _reply(send, status: int, detail: str) -> None:
    payload = json.dumps({"detail": detail}).encode("utf-8")
    await send({
        "type": "http.response.start", "status": status,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode()),
                    (b"connection", b"close")],
    })
    await send({"type": "http.response.body", "body": payload})

"""The API's defaults: localhost bind, bearer token for mutation (401/403), body limits (413), JSON only
(415), no wildcard CORS, the token never echoed. Over real HTTP."""
from __future__ import annotations

import socket

import httpx
import pytest

from testbed.api_live import real_service, serve
from api.security import NO_TOKEN_MESSAGE, TOKEN_ENV, resolve_token
from supervisor.config import ApiSettings, Config, ConfigError

TOKEN = "s3cret-token-for-tests"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
PATCH = {"collision": {"threshold_m": 0.6}}


@pytest.fixture
def service(tmp_path):
    with real_service(tmp_path) as svc:
        yield svc


def test_defaults_bind_localhost_8080_with_no_cors():
    s = Config().api
    assert (s.host, s.port, s.cors_origins) == ("127.0.0.1", 8080, [])


@pytest.mark.parametrize("method, path, body", [("PATCH", "/api/v1/config", PATCH),
                                                ("POST", "/api/v1/supervisor/reset", None)])
def test_mutation_is_disabled_without_a_configured_token(service, method, path, body):
    with serve(service, token=None) as c:
        r = c.request(method, path, json=body, headers=AUTH)
        assert r.status_code == 403
        assert r.json()["detail"] == NO_TOKEN_MESSAGE
    assert service.config() == Config()


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN},
                                     {"Authorization": f"Basic {TOKEN}"}, {"Authorization": "Bearer"},
                                     {"Authorization": f"Bearer {TOKEN}x"}])
@pytest.mark.parametrize("method, path, body", [("PATCH", "/api/v1/config", PATCH),
                                                ("POST", "/api/v1/supervisor/reset", None)])
def test_missing_or_wrong_token_is_401_and_changes_nothing(service, headers, method, path, body):
    with serve(service, token=TOKEN) as c:
        r = c.request(method, path, json=body, headers=headers)
        assert r.status_code == 401
        assert r.headers["www-authenticate"] == "Bearer"
        assert TOKEN not in r.text
    assert service.config() == Config()


def test_right_token_is_accepted(service):
    with serve(service, token=TOKEN) as c:
        r = c.patch("/api/v1/config", json=PATCH, headers=AUTH)
        assert r.status_code == 200, r.text
        assert r.json()["collision"]["threshold_m"] == 0.6


def test_reads_need_no_token(service):
    with serve(service, token=TOKEN) as c:
        assert c.get("/api/v1/status").status_code == 200
        assert c.get("/api/v1/config").status_code == 200


def test_oversized_body_is_413_with_and_without_content_length(service):
    with serve(service, token=TOKEN, max_body_bytes=1024) as c:
        big = b'{"collision": {"threshold_m": 0.6}, "pad": "' + b"x" * 2000 + b'"}'
        r = c.patch("/api/v1/config", content=big, headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code == 413

        def chunks():  # chunked transfer: no Content-Length, the limit must hold on the bytes received
            for _ in range(20):
                yield b" " * 200

        r = c.patch("/api/v1/config", content=chunks(), headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code == 413
        assert "content-length" not in {k.lower() for k in r.request.headers}
        # a small chunked body under the limit still goes through
        r = c.patch("/api/v1/config", content=iter([b'{"collision": ', b'{"threshold_m": 0.6}}']),
                    headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code == 200, r.text
    assert service.config().collision.threshold_m == 0.6


@pytest.mark.parametrize("ctype", ["text/plain", "application/x-www-form-urlencoded", ""])
def test_non_json_body_is_415(service, ctype):
    with serve(service, token=TOKEN) as c:
        headers = {**AUTH, "Content-Type": ctype} if ctype else AUTH
        r = c.patch("/api/v1/config", content=b'{"collision": {"threshold_m": 0.6}}', headers=headers)
        assert r.status_code == 415
    assert service.config() == Config()


def test_cors_only_for_listed_origins(service):
    with serve(service, token=TOKEN, cors_origins=["http://robot.local:3000"]) as c:
        ok = c.options("/api/v1/status", headers={"Origin": "http://robot.local:3000",
                                                 "Access-Control-Request-Method": "GET"})
        assert ok.headers.get("access-control-allow-origin") == "http://robot.local:3000"
        other = c.get("/api/v1/status", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in other.headers
    with serve(service) as c:  # no origins configured: no CORS headers at all
        r = c.get("/api/v1/status", headers={"Origin": "http://robot.local:3000"})
        assert "access-control-allow-origin" not in r.headers


def test_wildcard_cors_is_refused_by_the_settings():
    with pytest.raises(Exception, match="wildcard"):
        ApiSettings(cors_origins=["*"])


def _token_file(path, text: str, mode: int = 0o600):
    path.write_text(text)
    path.chmod(mode)
    return ApiSettings(token_file=str(path))


def test_token_from_env_then_file(tmp_path):
    settings = _token_file(tmp_path / "token", "from-file-0123456789\n")
    assert resolve_token(settings, environ={TOKEN_ENV: "from-env"}) == "from-env"
    assert resolve_token(settings, environ={}) == "from-file-0123456789"
    assert resolve_token(ApiSettings(), environ={}) is None
    with pytest.raises(ConfigError, match="api.token_file"):
        resolve_token(ApiSettings(token_file=str(tmp_path / "missing")), environ={})
    with pytest.raises(ConfigError, match="empty"):
        resolve_token(_token_file(tmp_path / "empty", "  \n"), environ={})


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o660, 0o601])
def test_a_token_file_group_or_others_may_access_is_refused(tmp_path, mode):
    with pytest.raises(ConfigError, match=rf"accessible by group or others \(mode 0{mode:o}\); chmod 600 it"):
        resolve_token(_token_file(tmp_path / "token", "a-long-enough-token-0123456789", mode), environ={})


def test_a_token_file_shorter_than_16_bytes_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="shorter than 16 bytes") as err:
        resolve_token(_token_file(tmp_path / "token", "  " + "x" * 15 + "\n"), environ={})  # 15 once stripped
    assert "\n" not in str(err.value)
    assert resolve_token(_token_file(tmp_path / "t16", "sixteen-bytes-ok"), environ={}) == "sixteen-bytes-ok"


def test_a_refused_token_file_stops_the_api_and_a_good_one_serves(tmp_path, service):
    from api.server import start_api

    bad = ApiSettings(port=0, token_file=str(tmp_path / "open"))
    (tmp_path / "open").write_text(TOKEN)
    (tmp_path / "open").chmod(0o644)
    with pytest.raises(ConfigError, match="accessible by group or others"):
        start_api(service, bad, environ={})
    _token_file(tmp_path / "token", TOKEN)
    good = ApiSettings(port=0, isolation="thread", token_file=str(tmp_path / "token"))  # uvicorn in this process
    server = start_api(service, good, environ={})
    try:
        r = httpx.patch(f"{server.url}/api/v1/config", json=PATCH, headers=AUTH, timeout=5)
        assert r.status_code == 200, r.text
    finally:
        server.stop()


def test_server_binds_where_asked_and_reports_the_port(service):
    with serve(service) as c:
        host, port = c.server.host, c.server.port
        assert host == "127.0.0.1" and port > 0
        with socket.create_connection((host, port), timeout=2):
            pass
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"http://{host}:{port}/api/v1/health", timeout=1)


def test_token_never_logged(service, caplog):
    with caplog.at_level("DEBUG"):
        with serve(service, token=TOKEN) as c:
            c.patch("/api/v1/config", json=PATCH, headers=AUTH)
            c.patch("/api/v1/config", json=PATCH, headers={"Authorization": "Bearer nope"})
    assert TOKEN not in caplog.text


def test_start_api_as_configured(tmp_path, service):
    from api.server import start_api

    assert start_api(service, ApiSettings(enabled=False), environ={}) is None
    server = start_api(service, ApiSettings(port=0), environ={TOKEN_ENV: TOKEN})
    try:
        assert server.host == "127.0.0.1"
        r = httpx.patch(f"{server.url}/api/v1/config", json=PATCH, headers=AUTH, timeout=5)
        assert r.status_code == 200
    finally:
        server.stop()
    with pytest.raises(ConfigError, match="token_file"):
        start_api(service, ApiSettings(port=0, token_file=str(tmp_path / "nope")), environ={})


def test_port_in_use_is_a_clear_start_error(service):
    with serve(service) as c:
        from api.app import create_app
        from api.server import ApiServer

        with pytest.raises(RuntimeError, match="failed to start"):
            ApiServer(create_app(service, ApiSettings(), None), "127.0.0.1", c.server.port).start()

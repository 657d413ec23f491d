"""The API under abuse, over real HTTP against the real service (issue 7); what tests/system/test_api_security.py
already covers (401/403, 413 with and without Content-Length, 415 for three types, CORS) is not repeated.

- schemathesis' stateful workflow (the links it infers: events -> event by id, tracks -> events by track)
  and a hypothesis state machine of PATCH config / GET config / reset / paged events, checked against a
  model: accepted patches change exactly what they say, rejected ones change nothing, every change and
  reset is one event, paging by cursor sees every event once.
- bodies: the exact size limit, a limit on reset too, JSON that nests too deeply, NaN, bad UTF-8, a bad
  Content-Length, +json types, a token in the query string.
- secrets: the token never appears in any log record (ours, uvicorn's error and access logs at trace
  level), in the event log file, or in a response; the guard compares with hmac.compare_digest.
"""
from __future__ import annotations

import inspect
import logging
import socket
import threading

import httpx
import pytest
import schemathesis
import uvicorn
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule, run_state_machine_as_test
from schemathesis import checks

import api.security
from testbed.api_live import real_service, scene_player, serve, wait_for
from api.app import create_app
from supervisor.config import ApiSettings, Config

TOKEN = "tok-9f3c1e7a-never-log-me"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
JSON = {"Content-Type": "application/json"}


@pytest.fixture
def service(tmp_path):
    with real_service(tmp_path) as svc:
        yield svc


# ---- schemathesis stateful -----------------------------------------------------------------------------------------

def test_schemathesis_stateful_workflow(tmp_path):
    with real_service(tmp_path) as svc, serve(svc, token=TOKEN) as client, scene_player(svc) as scene:
        scene.approach()  # tracks, forecasts and collision episodes, so the inferred links have data to follow
        wait_for(lambda: svc.tracks() and svc.history.query(kind="collision"), 15.0, what="a live scene")
        base = str(client.base_url)
        schema = schemathesis.openapi.from_url(f"{base}/openapi.json").exclude(path="/api/v1/stream")
        workflow = schema.as_state_machine()
        assert workflow.bundles, "schemathesis inferred no links: the stateful run would be stateless"

        class Workflow(workflow):
            def get_call_kwargs(self, case):
                return {"base_url": base, "headers": AUTH}

            def validate_response(self, response, case, **kwargs):
                case.validate_response(response, checks=[checks.not_a_server_error, checks.status_code_conformance,
                                                         checks.content_type_conformance,
                                                         checks.response_schema_conformance])

        Workflow.run(settings=settings(max_examples=15, stateful_step_count=6, deadline=None, database=None,
                                       suppress_health_check=list(HealthCheck)))


# ---- our own state machine: config / reset / events ----------------------------------------------------------------

GOOD_PATCHES = st.one_of(
    st.builds(lambda v: {"collision": {"threshold_m": v}}, st.floats(0.05, 20.0)),
    st.builds(lambda v: {"policy": {"kind": v}}, st.sampled_from(["paper", "ttc", "stop_circle", "none"])),
    st.builds(lambda v: {"supervisor": {"cmd_timeout_s": v}}, st.floats(0.01, 60.0)),
    st.builds(lambda v: {"prediction": {"horizons_s": v}}, st.lists(st.floats(0.0, 60.0), min_size=1, max_size=4)),
    st.builds(lambda a, b: {"policy": {"ttc": {"min_scale": a, "stop_ttc_s": b}}}, st.floats(0, 1), st.floats(0, 60)),
)
BAD_BODIES = st.sampled_from([
    b'{"collision": {"threshold_m": 0}}', b'{"collision": {"threshold_m": 25}}', b'{"collision": {"treshold_m": 1}}',
    b'{"nope": {}}', b'{"policy": {"kind": "yolo"}}', b'{"collision": {"threshold_m": NaN}}',
    b'{"collision": {"threshold_m": "far"}}', b'[1, 2]', b'"config"',
    b'{"api": {"cors_origins": ["*"]}}', b"{", b"\xff\xfe\x00", b"[" * 5000 + b"]" * 5000,
    b'{"prediction": {"horizons_s": []}}', b'{"camera": {"min_range_m": 7, "max_range_m": 6}}',
])
BAD_AUTH = st.sampled_from([{}, {"Authorization": "Bearer wrong"}, {"Authorization": f"Token {TOKEN}"},
                            {"Authorization": f"Bearer {TOKEN[:-1]}"}, {"Authorization": "Bearer " + TOKEN * 2}])


def _deep_merge(base: dict, patch: dict) -> dict:
    out = dict(base)
    for k, v in patch.items():
        out[k] = _deep_merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


class ConfigApi(RuleBasedStateMachine):
    """Real HTTP against the real service; ``self.model`` is what GET /config must say."""

    client: httpx.Client = None  # set by the test
    service = None

    @initialize()
    def start(self):
        self.model = self.client.get("/api/v1/config").json()
        self.expected_events = len(self._all_events())

    def _all_events(self) -> list[dict]:
        """Every event, paged by the cursor link with a small page size."""
        assert self.service.events.flush(10.0)
        items, cursor = [], None
        while True:
            params = {"limit": 7, **({} if cursor is None else {"cursor": cursor})}
            r = self.client.get("/api/v1/events", params=params)
            assert r.status_code == 200, r.text
            page = r.json()
            items += page["items"]
            cursor = page["next_cursor"]
            if cursor is None:
                return items

    def _refused(self, new: dict) -> bool:
        """The live-config contract for GOOD_PATCHES' keys: horizons need a restart; a smaller threshold, policy
        none, a longer timeout, a larger min_scale or a smaller stop_ttc_s weakens supervision."""
        old = self.model
        return (new["prediction"]["horizons_s"] != old["prediction"]["horizons_s"]
                or new["collision"]["threshold_m"] < old["collision"]["threshold_m"]
                or (new["policy"]["kind"] == "none" != old["policy"]["kind"])
                or new["supervisor"]["cmd_timeout_s"] > old["supervisor"]["cmd_timeout_s"]
                or new["policy"]["ttc"]["min_scale"] > old["policy"]["ttc"]["min_scale"]
                or new["policy"]["ttc"]["stop_ttc_s"] < old["policy"]["ttc"]["stop_ttc_s"])

    @rule(patch=GOOD_PATCHES)
    def patch_good(self, patch):
        r = self.client.patch("/api/v1/config", json=patch, headers=AUTH)
        new = Config.model_validate(_deep_merge(self.model, patch)).model_dump(mode="json")
        if self._refused(new):
            assert r.status_code == 409 and "restart" in r.json()["detail"], (patch, r.text)
            assert self.client.get("/api/v1/config").json() == self.model
            return
        assert r.status_code == 200, r.text
        self.model = new
        assert r.json() == self.model
        self.expected_events += 1

    @rule(body=BAD_BODIES)
    def patch_bad(self, body):
        r = self.client.patch("/api/v1/config", content=body, headers={**AUTH, **JSON})
        assert r.status_code == 422, (body[:60], r.status_code, r.text)
        errors = r.json()["errors"]
        assert errors and all(e["field"] and e["message"] for e in errors)

    @rule(headers=BAD_AUTH, patch=GOOD_PATCHES)
    def patch_unauthorised(self, headers, patch):
        r = self.client.patch("/api/v1/config", json=patch, headers=headers)
        assert r.status_code == 401 and TOKEN not in r.text

    @rule(headers=BAD_AUTH)
    def reset_unauthorised(self, headers):
        assert self.client.post("/api/v1/supervisor/reset", headers=headers).status_code == 401

    @rule()
    def reset(self):
        r = self.client.post("/api/v1/supervisor/reset", headers=AUTH)
        assert r.status_code == 200, r.text
        assert isinstance(r.json()["reset"], bool)
        self.expected_events += 1

    @rule()
    def events_page_through(self):
        items = self._all_events()
        ids = [e["id"] for e in items]
        assert ids == sorted(set(ids)), "paging repeated or reordered an event"
        assert len(items) == self.expected_events
        for e in items[-3:]:
            one = self.client.get(f"/api/v1/events/{e['id']}")
            assert one.status_code == 200 and one.json()["id"] == e["id"]

    @invariant()
    def config_is_the_model(self):
        if hasattr(self, "model"):
            assert self.client.get("/api/v1/config").json() == self.model


def test_config_reset_events_state_machine(service):
    with serve(service, token=TOKEN) as client:
        ConfigApi.client, ConfigApi.service = client, service
        try:
            run_state_machine_as_test(ConfigApi, settings=settings(
                max_examples=12, stateful_step_count=12, deadline=None, database=None,
                suppress_health_check=list(HealthCheck)))
        finally:
            ConfigApi.client = ConfigApi.service = None


# ---- bodies and content types not covered by test_api_security.py ------------------------------------------------

def test_body_limit_boundary_and_reset_body_limit(service):
    limit = 512
    with serve(service, token=TOKEN, max_body_bytes=limit) as c:
        patch = b'{"collision": {"threshold_m": 0.6}}'
        exact = patch + b" " * (limit - len(patch))
        assert c.patch("/api/v1/config", content=exact, headers={**AUTH, **JSON}).status_code == 200
        assert c.patch("/api/v1/config", content=exact + b" ", headers={**AUTH, **JSON}).status_code == 413
        assert c.post("/api/v1/supervisor/reset", content=b"{}" + b" " * limit,
                      headers={**AUTH, **JSON}).status_code == 413
        # the limit holds before authentication: an anonymous flood is cut off just the same
        assert c.patch("/api/v1/config", content=exact + b" ", headers=JSON).status_code == 413


@pytest.mark.parametrize("ctype, status", [("application/json; charset=utf-8", 200),
                                           ("application/merge-patch+json", 200), ("APPLICATION/JSON", 200), ("multipart/form-data; boundary=x", 415),
                                           ("application/xml", 415), ("application/jsonx", 415)])
def test_content_types(service, ctype, status):
    with serve(service, token=TOKEN) as c:
        r = c.patch("/api/v1/config", content=b'{"collision": {"threshold_m": 0.6}}',
                    headers={**AUTH, "Content-Type": ctype})
        assert r.status_code == status, r.text
    assert (service.config().collision.threshold_m == 0.6) == (status == 200)


def _raw(port: int, request: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(request)
        chunks = []
        while True:
            data = s.recv(65536)
            if not data:
                return b"".join(chunks)
            chunks.append(data)


@pytest.mark.parametrize("length", [b"abc", b"-1", b"1e3"])
def test_invalid_content_length_is_400(service, length):
    with serve(service, token=TOKEN) as c:
        reply = _raw(c.server.port, b"PATCH /api/v1/config HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " +
                     TOKEN.encode() + b"\r\nContent-Type: application/json\r\nContent-Length: " + length +
                     b"\r\nConnection: close\r\n\r\n{}")
    assert reply.split(b"\r\n", 1)[0].split(b" ")[1] == b"400", reply[:200]
    assert service.config() == Config()


def test_token_in_the_query_string_is_not_a_token(service):
    with serve(service, token=TOKEN) as c:
        r = c.patch(f"/api/v1/config?token={TOKEN}&access_token={TOKEN}", json={"collision": {"threshold_m": 0.6}})
        assert r.status_code == 401
    assert service.config() == Config()


# ---- secrets never logged, constant-time comparison --------------------------------------------------------------

class _AllRecords(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.NOTSET)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(f"{record.name} {record.levelname} {record.getMessage()} {record.args!r}")


def test_token_never_in_any_log_the_event_log_or_a_response(service, tmp_path, capfd):
    """uvicorn with its access log on at trace level (the shipped ApiServer keeps it off), every record of
    every logger caught at the root, plus whatever reached stdout/stderr."""
    handler = _AllRecords()
    # uvicorn's own loggers may not propagate (an earlier server's dictConfig): listen on each directly
    loggers = [logging.getLogger(n) for n in ("", "uvicorn", "uvicorn.error", "uvicorn.access", "uvicorn.asgi")]
    old_levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.addHandler(handler)
        lg.setLevel(1)
    app = create_app(service, ApiSettings(port=0), TOKEN)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_config=None, access_log=True,
                                           log_level="trace", lifespan="off", ws="none"))
    server.install_signal_handlers = lambda: None
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started, 10.0, what="uvicorn")
        port = server.servers[0].sockets[0].getsockname()[1]
        bodies = []
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as c:
            for headers in (AUTH, {"Authorization": f"Bearer {TOKEN}x"}, {"Authorization": TOKEN}):
                bodies.append(c.patch("/api/v1/config", json={"collision": {"threshold_m": 0.6}}, headers=headers))
                bodies.append(c.patch("/api/v1/config", json={"collision": {"nope": 1}}, headers=headers))
                bodies.append(c.post("/api/v1/supervisor/reset", headers=headers))
            bodies += [c.get(p) for p in ("/api/v1/status", "/api/v1/config", "/api/v1/events", "/api/v1/metrics",
                                          "/api/v1/ready", "/openapi.json")]
    finally:
        server.should_exit = True
        thread.join(10)
        for lg, level in zip(loggers, old_levels):
            lg.removeHandler(handler)
            lg.setLevel(level)
    out, err = capfd.readouterr()
    text = "\n".join(handler.lines) + out + err
    assert "PATCH /api/v1/config" in text and "uvicorn" in text, "the capture saw no access log: test is blind"
    assert TOKEN not in text
    for r in bodies:
        assert TOKEN not in r.text and TOKEN not in str(r.headers)
    assert service.events.flush(5.0)
    db = service.events.path
    for suffix in ("", "-wal"):
        try:
            raw = open(db + suffix, "rb").read()
        except FileNotFoundError:
            continue
        assert TOKEN.encode() not in raw


def test_token_is_compared_with_hmac_compare_digest(service, monkeypatch):
    calls = []
    real = api.security.hmac.compare_digest

    def recording(a, b):
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(api.security.hmac, "compare_digest", recording)
    with serve(service, token=TOKEN) as c:
        for presented, status in ((TOKEN, 200), ("wrong", 401), (TOKEN + "x", 401), (TOKEN[:-1], 401)):
            r = c.post("/api/v1/supervisor/reset", headers={"Authorization": f"Bearer {presented}"})
            assert r.status_code == status
    assert calls == [(p.encode(), TOKEN.encode()) for p in (TOKEN, "wrong", TOKEN + "x", TOKEN[:-1])]
    # and nothing else in the guard compares the secret: no == / != / startswith on it
    src = inspect.getsource(api.security.require_token)
    assert "compare_digest" in src
    for pattern in ("== expected", "expected ==", "!= expected", "expected !=", "startswith(expected"):
        assert pattern not in src

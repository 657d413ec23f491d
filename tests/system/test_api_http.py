"""Every endpoint over real HTTP (uvicorn on a free port, httpx), against the supervisor service with a
real SQLite event log in tmp_path: filters, pagination, config validation (422 naming the field, nothing
changed), the reset flow, metrics and the live stream."""
from __future__ import annotations

import csv
import io
import json
import threading

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from testbed.api_live import real_service, scene_player, seed_events, serve, wait_for
from perception.types import OdomSample, RobotState
from supervisor.config import Config
from supervisor.gate import Command

TOKEN = "http-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def service(tmp_path):
    with real_service(tmp_path) as svc:
        yield svc


@pytest.fixture
def client(service):
    with serve(service, token=TOKEN) as c:
        yield c


def _collisions():
    """18 collision episodes over three horizons, two classes and three tracks, at stamps 100..117 s."""
    out = []
    for i in range(18):
        out.append(dict(kind="collision", start_s=100.0 + i, horizon_s=(1.0, 3.0, 5.0)[i % 3],
                        track_id=i % 3 + 1, class_name="person" if i % 2 == 0 else "dog",
                        predicted_distance_m=0.1 + 0.01 * i, actual_distance_m=2.0 + 0.1 * i,
                        robot_speed_mps=0.5, object_speed_mps=1.0 + 0.1 * (i % 3)))
    return out


@pytest.fixture
def seeded(service):
    return seed_events(service, _collisions())


def test_health_and_openapi(client):
    r = client.get("/api/v1/health")
    assert r.status_code == 200 and r.json()["status"] == "ok"
    spec = client.get("/openapi.json").json()
    assert {"/api/v1/status", "/api/v1/events/{event_id}", "/api/v1/config", "/api/v1/stream"} <= set(spec["paths"])
    assert client.get("/docs").status_code == 200


def test_ready_is_503_until_inputs_arrive_then_200(client, service):
    r = client.get("/api/v1/ready")
    assert r.status_code == 503
    body = r.json()
    assert body == {"ready": False, "checks": {"inputs_fresh": False, "model_loaded": False, "log_writable": True},
                    "reasons": ["inputs_fresh", "model_loaded"]}
    with scene_player(service):
        r = wait_for(lambda: (lambda r: r if r.status_code == 200 else None)(client.get("/api/v1/ready")),
                     what="ready")
        assert r.json() == {"ready": True, "checks": dict.fromkeys(body["checks"], True), "reasons": []}


def test_status_is_the_service_snapshot(client, service):
    r = client.get("/api/v1/status")
    assert r.status_code == 200
    assert r.json()["state"] == "starting" == service.status().state
    with scene_player(service):
        wait_for(lambda: client.get("/api/v1/status").json()["state"] == "clear", what="clear")
        body = client.get("/api/v1/status").json()
        assert set(body["inputs"]) == {"camera", "odom", "commands"}
        assert body["inputs"]["camera"]["count"] >= 1 and body["inputs"]["camera"]["age_s"] is not None
        assert body["decision"]["action"] == "continue"
        assert body["events"]["writable"] is True
        assert {"lvs_mps", "avs_radps"} <= set(body["egomotion"])


def test_tracks_carry_attributes_and_forecasts(client, service):
    assert client.get("/api/v1/tracks").json() == []
    with scene_player(service) as scene:
        scene.approach()
        tracks = wait_for(lambda: [t for t in client.get("/api/v1/tracks").json() if t["forecast"]],
                          what="a track with its forecast")
    t = tracks[0]
    assert t["class_name"] == "person" and t["dynamic"] and t["alive"]
    assert {"position", "velocity", "speed_mps", "heading_rad", "accel_mps2", "covariance", "hits", "age_s"} <= set(t)
    assert [p["horizon_s"] for p in t["forecast"]["predictions"]] == [1.0, 3.0, 5.0]
    assert all(len(p["position"]) == 2 and isinstance(p["collision"], bool) for p in t["forecast"]["predictions"])


def test_events_page_through_with_the_cursor(client, seeded):
    seen, cursor, pages = [], None, 0
    while True:
        params = {"limit": 5, **({"cursor": cursor} if cursor is not None else {})}
        page = client.get("/api/v1/events", params=params).json()
        seen += page["items"]
        pages += 1
        cursor = page["next_cursor"]
        if cursor is None:
            break
        assert len(page["items"]) == 5 and cursor == page["items"][-1]["id"]
    collisions = [e for e in seen if e["kind"] == "collision"]
    assert len(collisions) == 18
    ids = [e["id"] for e in seen]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    assert pages == -(-len(seen) // 5) + (1 if len(seen) % 5 == 0 else 0)
    assert all("snapshot" not in e for e in seen)


@pytest.mark.parametrize("params, expected", [
    ({"horizon_s": 3.0}, lambda e: e["horizon_s"] == 3.0),
    ({"class_name": "dog"}, lambda e: e["class_name"] == "dog"),
    ({"track_id": 2}, lambda e: e["track_id"] == 2),
    ({"since_s": 105.0, "until_s": 110.0}, lambda e: 105.0 <= e["start_s"] <= 110.0),
    ({"class_name": "person", "horizon_s": 1.0}, lambda e: e["class_name"] == "person" and e["horizon_s"] == 1.0),
])
def test_event_filters(client, seeded, params, expected):
    items = client.get("/api/v1/events", params={"kind": "collision", "limit": 1000, **params}).json()["items"]
    want = [e for e in _collisions() if expected(e)]
    assert len(items) == len(want) > 0
    assert all(expected(e) for e in items)


def test_event_kind_filter(client, seeded):
    items = client.get("/api/v1/events", params={"kind": "collision", "limit": 1000}).json()["items"]
    assert len(items) == 18 and {e["kind"] for e in items} == {"collision"}
    assert client.get("/api/v1/events", params={"kind": "no-such-kind"}).json() == {"items": [], "next_cursor": None}


@pytest.mark.parametrize("params", [{"limit": 0}, {"limit": 1001}, {"cursor": -1}, {"cursor": "abc"},
                                    {"horizon_s": "soon"}, {"track_id": -3}])
def test_bad_event_query_is_422(client, params):
    assert client.get("/api/v1/events", params=params).status_code == 422


def test_event_by_id_with_snapshot_and_404(client, seeded):
    first = client.get("/api/v1/events", params={"kind": "collision", "limit": 1}).json()["items"][0]
    r = client.get(f"/api/v1/events/{first['id']}")
    assert r.status_code == 200
    body = r.json()
    assert body["id"] == first["id"] and body["kind"] == "collision" and "snapshot" in body
    assert client.get("/api/v1/events/999999").status_code == 404
    assert client.get("/api/v1/events/not-a-number").status_code == 422


def test_summary_is_table_ii_with_filters(client, seeded):
    rows = client.get("/api/v1/events/summary").json()["rows"]
    by_h = {r["horizon_s"]: r for r in rows}
    assert {h: by_h[h]["count"] for h in (1.0, 3.0, 5.0)} == {1.0: 6, 3.0: 6, 5.0: 6}
    want = [e["predicted_distance_m"] for e in _collisions() if e["horizon_s"] == 1.0]
    assert by_h[1.0]["predicted_distance_m"]["min"] == pytest.approx(min(want))
    assert by_h[1.0]["predicted_distance_m"]["max"] == pytest.approx(max(want))
    assert by_h[1.0]["predicted_distance_m"]["mean"] == pytest.approx(sum(want) / len(want))
    dogs = client.get("/api/v1/events/summary", params={"class_name": "dog"}).json()["rows"]
    assert sum(r["count"] for r in dogs) == 9


def test_export_csv_and_json_streamed_with_filters(client, seeded):
    r = client.get("/api/v1/events/export", params={"format": "csv", "kind": "collision", "horizon_s": 5.0})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert "attachment" in r.headers["content-disposition"]
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == 6 and all(float(row["horizon_s"]) == 5.0 for row in rows)
    r = client.get("/api/v1/events/export", params={"format": "json", "kind": "collision"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/json")
    assert len(json.loads(r.text)) == 18
    assert client.get("/api/v1/events/export", params={"format": "xml"}).status_code == 422


def test_get_config_is_the_model(client, service):
    r = client.get("/api/v1/config")
    assert r.status_code == 200
    assert Config.model_validate(r.json()) == service.config()


def test_patch_config_applies_a_partial_update(client, service):
    r = client.patch("/api/v1/config", json={"collision": {"threshold_m": 0.8}, "policy": {"kind": "ttc"}},
                     headers=AUTH)
    assert r.status_code == 200, r.text
    assert r.json()["collision"]["threshold_m"] == 0.8
    cfg = service.config()
    assert (cfg.collision.threshold_m, cfg.policy.kind) == (0.8, "ttc")
    assert cfg.collision.alive_threshold_m == Config().collision.alive_threshold_m  # untouched keys kept
    assert client.get("/api/v1/config").json()["policy"]["kind"] == "ttc"
    events = client.get("/api/v1/events", params={"kind": "config"}).json()["items"]
    assert len(events) == 1 and "collision.threshold_m" in events[0]["reason"] and "policy.kind" in events[0]["reason"]


@pytest.mark.parametrize("body, field", [
    ({"collision": {"threshold_m": "far"}}, "collision.threshold_m"),          # wrong type
    ({"collision": {"threshold_m": -1.0}}, "collision.threshold_m"),           # out of range
    ({"supervisor": {"release_cycles": 0}}, "supervisor.release_cycles"),      # out of range (int)
    ({"policy": {"nmae": "paper"}}, "policy.nmae"),                            # unknown key
    ({"no_such_section": {}}, "no_such_section"),                              # unknown section
    ({"policy": 5}, "policy"),                                                 # wrong shape
    ({"prediction": {"horizons_s": "1,3,5"}}, "prediction.horizons_s"),        # wrong shape
    ({"policy": {"kind": "magic"}}, "policy.kind"),                            # not one of the choices
    ([{"policy": {"kind": "ttc"}}], "<root>"),                                 # not an object
])
def test_bad_config_is_422_naming_the_field_and_changes_nothing(client, service, body, field):
    before = client.get("/api/v1/config").json()
    r = client.patch("/api/v1/config", json=body, headers=AUTH)
    assert r.status_code == 422, r.text
    err = r.json()
    assert field in [e["field"] for e in err["errors"]], err
    assert field in err["detail"]
    assert client.get("/api/v1/config").json() == before
    assert service.config() == Config.model_validate(before)
    assert client.get("/api/v1/events", params={"kind": "config"}).json()["items"] == []


@pytest.mark.parametrize("body, field, says", [
    ({"events": {"path": "/tmp/elsewhere.sqlite"}}, "events.path", "restart"),       # restart-only
    ({"tracker": {"kind": "paper"}}, "tracker.kind", "restart"),
    ({"policy": {"kind": "none"}}, "policy.kind", "needs a restart with the new config"),  # weakening
    ({"supervisor": {"odom_timeout_s": 60}}, "supervisor.odom_timeout_s", "needs a restart with the new config"),
])
def test_a_restart_only_or_weakening_change_is_409_naming_the_key(client, service, body, field, says):
    r = client.patch("/api/v1/config", json=body, headers=AUTH)
    assert r.status_code == 409, r.text
    err = r.json()
    assert [e["field"] for e in err["errors"]] == [field] and says in err["detail"], err
    assert service.config() == Config()
    assert client.get("/api/v1/events", params={"kind": "config"}).json()["items"] == []


def test_an_accepted_change_names_the_rest_client(client, service):
    assert client.patch("/api/v1/config", json={"supervisor": {"odom_timeout_s": 0.3}}, headers=AUTH).status_code == 200
    [event] = client.get("/api/v1/events", params={"kind": "config"}).json()["items"]
    assert "by REST 127.0.0.1" in event["reason"], event


def test_malformed_json_is_422(client, service):
    r = client.patch("/api/v1/config", content=b'{"policy": ', headers={**AUTH, "Content-Type": "application/json"})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "<root>"
    assert service.config() == Config()


def test_reset_flow_clears_a_latched_fault(tmp_path):
    now = [1000.0]
    cfg = Config.model_validate({"supervisor": {"latch_faults": True}})
    with real_service(tmp_path, cfg, clock=lambda: now[0]) as service, serve(service, token=TOKEN) as c:
        def feed():
            t = now[0]
            service.on_odom(OdomSample(t, 0.0, 0.0, 0.0, 0.0, 0.0))
            service.on_frame([], [], RobotState(0.0, 0.0, 0.0, 0.0, 0.0, t), t)
            service.on_command(Command(0.3), t)

        def state():
            return c.get("/api/v1/status").json()

        feed()
        assert state()["state"] == "clear"
        assert c.post("/api/v1/supervisor/reset", headers=AUTH).json() == {"reset": False, "state": "clear"}
        now[0] += 1.0  # inputs go stale
        service.tick()
        assert state()["state"] == "fault" and state()["latched"] is True
        now[0] += 0.05
        feed()  # inputs are back, but the fault is latched
        assert state()["state"] == "fault"
        assert c.post("/api/v1/supervisor/reset").status_code == 401
        assert state()["state"] == "fault"
        r = c.post("/api/v1/supervisor/reset", headers=AUTH)
        assert r.status_code == 200 and r.json() == {"reset": True, "state": "holding"}
        assert state()["latched"] is False
        assert c.post("/api/v1/supervisor/reset", headers=AUTH).json() == {"reset": False, "state": "holding"}
        assert service.events.flush(5.0)
        faults = c.get("/api/v1/events", params={"kind": "fault"}).json()["items"]
        resets = c.get("/api/v1/events", params={"kind": "reset"}).json()["items"]
        assert len(faults) == 1
        assert [e["reason"] for e in resets] == ["operator reset refused", "operator reset accepted",
                                                 "operator reset refused"]
        assert resets[0]["start_s"] == 1000.0


def test_metrics_in_prometheus_text_format(client, service):
    client.get("/api/v1/status")
    r = client.get("/api/v1/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    families = {f.name: f for f in text_string_to_metric_families(r.text)}
    state = [s for s in families["deepspatial_state"].samples if s.value == 1.0]
    assert [s.labels["state"] for s in state] == [service.status().state]
    assert "deepspatial_events_written" in families and "deepspatial_events_queue_depth" in families
    reqs = [s for s in families["deepspatial_http_requests"].samples
            if s.name == "deepspatial_http_requests_total" and s.labels["route"] == "/api/v1/status"]
    assert reqs and reqs[0].value >= 1


def test_each_app_has_its_own_registry(service):
    with serve(service) as a, serve(service) as b:
        a.get("/api/v1/status")
        a.get("/api/v1/status")
        text_b = b.get("/api/v1/metrics").text
        assert 'route="/api/v1/status"' not in text_b


def _read_sse(response, n):
    """The first ``n`` SSE messages of a streaming httpx response, as (event, data) pairs."""
    out, event, data = [], None, []
    for line in response.iter_lines():
        if line.startswith("event:"):
            event = line[6:].strip()
        elif line.startswith("data:"):
            data.append(line[5:].strip())
        elif line == "" and data:
            out.append((event, json.loads("\n".join(data))))
            event, data = None, []
            if len(out) >= n:
                break
    return out


def test_stream_yields_status_and_tracks_then_closes(service):
    with serve(service, stream_hz=20.0) as c:
        with c.stream("GET", "/api/v1/stream", params={"max_messages": 3}) as r:
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
            messages = _read_sse(r, 10)  # asks for more than the server sends: it must end the stream
        assert [e for e, _ in messages] == ["snapshot"] * 3
        assert all(set(d) == {"status", "tracks"} and "state" in d["status"] for _, d in messages)


def test_stream_ends_when_the_client_disconnects(service):
    with serve(service, stream_hz=20.0) as c:
        streams = c.server.app.state.streams
        with c.stream("GET", "/api/v1/stream") as r:
            lines = r.iter_lines()
            assert next(line for line in lines if line.startswith("data:"))
            wait_for(lambda: streams.open == 1, what="one open stream")
            assert next(line for line in lines if line.startswith("data:"))  # still streaming
        wait_for(lambda: streams.open == 0, what="the stream to end after the client left")


def test_stream_ends_when_the_server_shuts_down(service):
    with serve(service, stream_hz=20.0) as c:
        server = c.server
        got, ended = [], threading.Event()

        def reader():
            try:
                with httpx.stream("GET", f"{server.url}/api/v1/stream", timeout=10) as r:
                    for line in r.iter_lines():
                        got.append(line)
            except httpx.HTTPError:
                pass
            ended.set()

        t = threading.Thread(target=reader, daemon=True)
        t.start()
        wait_for(lambda: any(line.startswith("data:") for line in got), what="a first snapshot")
        stopper = threading.Thread(target=server.stop, daemon=True)
        stopper.start()
        assert ended.wait(10), "the stream did not end on shutdown"
        stopper.join(10)
        assert not stopper.is_alive() and not server.running


def test_unreadable_event_log_is_503_not_500(tmp_path):
    from supervisor.build import build_service
    from supervisor.events.writer import EventWriter

    missing = EventWriter(tmp_path / "never-started" / "events.sqlite")  # never started: no file to read
    with serve(build_service(events=missing)) as c:
        for path in ("/api/v1/events", "/api/v1/events/summary", "/api/v1/events/1", "/api/v1/events/export"):
            r = c.get(path)
            assert r.status_code == 503 and "event log unavailable" in r.json()["detail"], (path, r.text)
        assert c.get("/api/v1/status").status_code == 200
        assert c.get("/api/v1/ready").json()["checks"]["log_writable"] is False
        assert c.get("/api/v1/metrics").status_code == 200


def test_metrics_follow_the_scene(client, service):
    with scene_player(service) as scene:
        scene.approach()
        wait_for(lambda: service.state.value == "stopped", 15.0, what="the stop")
        assert service.events.flush(5.0)
        # The person halts at 1.2 m, so the stop may clear into holding while this runs (it did on a busy CI
        # machine): read the gauge between two equal readings of the service's state and compare with that.
        for _ in range(20):
            before = service.state.value
            families = {f.name: f for f in text_string_to_metric_families(client.get("/api/v1/metrics").text)}
            if service.state.value == before:
                break
        else:
            raise AssertionError("the state changed during every one of 20 metrics reads")
    assert before in ("stopped", "holding"), before
    decisions = {s.labels["action"]: s.value for s in families["deepspatial_decisions"].samples
                 if s.name == "deepspatial_decisions_total"}
    assert decisions["stop"] >= 1 and decisions["continue"] >= 1
    assert [s.labels["state"] for s in families["deepspatial_state"].samples] == [before]
    rates = {s.labels["input"]: s.value for s in families["deepspatial_input_rate_hz"].samples}
    assert set(rates) == {"camera", "odom", "commands"} and all(r > 0 for r in rates.values())
    episodes = [s for s in families["deepspatial_collision_episodes"].samples if s.name.endswith("_total")]
    assert sum(s.value for s in episodes) >= 1
    stages = {s.labels["stage"] for s in families["deepspatial_latency_milliseconds"].samples}
    assert "decision_ms" in stages


def test_live_streams_are_bounded(service):
    with serve(service, stream_hz=20.0) as c:
        c.server.app.state.streams.limit = 1
        with c.stream("GET", "/api/v1/stream") as first:
            lines = first.iter_lines()
            assert next(line for line in lines if line.startswith("data:"))
            second = c.get("/api/v1/stream")
            assert second.status_code == 503 and "too many live streams" in second.json()["detail"]
        wait_for(lambda: c.server.app.state.streams.open == 0, what="the first stream to end")
        with c.stream("GET", "/api/v1/stream", params={"max_messages": 1}) as again:
            assert again.status_code == 200

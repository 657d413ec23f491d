"""The REST API in a process of its own (api/process.py, ``api.isolation: process``, the default under
``deepspatial run``): it serves the real, running service's snapshots over real HTTP, mutations reach the
service in the parent, events come from the SQLite file, and it never outlives or outwaits its parent."""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import httpx
import pytest

from testbed.api_live import real_service, scene_player, wait_for
from api.handle import SNAPSHOT_STALE_S
from api.process import ApiProcess
from api.routes import readiness
from api.server import start_api
from supervisor.config import ApiSettings
from supervisor.status import InputStatus, Status

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "t" * 32
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.fixture
def served(tmp_path):
    with real_service(tmp_path) as service:
        server = start_api(service, ApiSettings(port=0), environ={"DEEPSPATIAL_API_TOKEN": TOKEN})
        try:
            with httpx.Client(base_url=server.url, timeout=10.0) as client:
                yield service, server, client
        finally:
            server.stop()


def test_the_default_serves_from_another_process_what_the_running_service_sees(served):
    service, server, client = served
    assert isinstance(server, ApiProcess) and server.pid != os.getpid() and _alive(server.pid)
    with scene_player(service) as scene:
        wait_for(lambda: client.get("/api/v1/status").json()["state"] == "clear", 10.0, what="clear over HTTP")
        scene.approach()
        wait_for(lambda: client.get("/api/v1/status").json()["state"] == "stopped", 15.0,
                 what="stopped over HTTP once the person comes at the robot")
        status = client.get("/api/v1/status").json()
        assert 0.0 <= status["snapshot_age_s"] <= SNAPSHOT_STALE_S
        assert status["decision"]["action"] == "stop"
        people = [t for t in client.get("/api/v1/tracks").json() if t["class_name"] == "person"]
        assert people and people[0]["forecast"] and len(people[0]["forecast"]["predictions"]) == 3
    # events are read from the SQLite file the parent writes: the transitions are there
    wait_for(lambda: any(e["state"] == "stopped" for e in
                         client.get("/api/v1/events", params={"kind": "transition"}).json()["items"]),
             10.0, what="the transition to stopped in the log")
    metrics = client.get("/api/v1/metrics").text
    assert 'deepspatial_state{state="' in metrics and "deepspatial_http_requests" in metrics


def test_mutations_reach_the_service_in_the_parent(served):
    service, server, client = served
    r = client.patch("/api/v1/config", json={"collision": {"threshold_m": 0.65}}, headers=AUTH)
    assert r.status_code == 200 and r.json()["collision"]["threshold_m"] == 0.65
    assert service.config().collision.threshold_m == 0.65  # the parent's, not a copy's
    assert client.get("/api/v1/config").json()["collision"]["threshold_m"] == 0.65
    bad = client.patch("/api/v1/config", json={"collision": {"threshold_m": -1}}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "collision.threshold_m"
    assert service.config().collision.threshold_m == 0.65
    assert client.patch("/api/v1/config", json={"collision": {"threshold_m": 0.7}}).status_code == 401
    reset = client.post("/api/v1/supervisor/reset", headers=AUTH).json()
    assert reset == {"reset": False, "state": service.state.value}  # nothing latched: refused, and said so
    assert service.events.flush(5.0)
    kinds = [e["kind"] for e in client.get("/api/v1/events").json()["items"]]
    assert kinds.count("config") == 1 and "reset" in kinds


def test_stop_ends_the_process_even_with_a_live_stream_open(served):
    service, server, client = served
    with client.stream("GET", "/api/v1/stream") as stream:
        first = next(line for line in stream.iter_lines() if line.startswith("data: "))
        assert json.loads(first[6:])["status"]["state"] == service.state.value
        pid = server.pid
        t0 = time.monotonic()
        server.stop()
        assert not _alive(pid) and not server.running
        assert time.monotonic() - t0 < 5.0


def test_a_killed_api_process_is_started_again_on_its_port(served):
    """SIGKILL the child (out of memory, a crash): a new one serves the same URL, PATCH still reaches the parent."""
    service, server, client = served
    url, first_pid = server.url, server.pid
    os.kill(first_pid, signal.SIGKILL)
    wait_for(lambda: not server.running, 10.0, what="the dead API process noticed")
    # a new Python process's imports: seconds on a quiet machine, tens of seconds beside two CPU hogs
    wait_for(lambda: server.running and server.restarts == 1, 60.0, what="the API process started again")
    assert server.url == url and server.pid != first_pid and _alive(server.pid) and not _alive(first_pid)
    assert client.get("/api/v1/status").json()["state"] == service.state.value
    r = client.patch("/api/v1/config", json={"collision": {"threshold_m": 0.55}}, headers=AUTH)
    assert r.status_code == 200 and service.config().collision.threshold_m == 0.55
    assert client.get("/api/v1/config").json()["collision"]["threshold_m"] == 0.55
    pid = server.pid
    server.stop()  # told to stop: no restart
    assert not _alive(pid) and not server.running and server.restarts == 1


def test_the_api_process_exits_when_its_parent_is_killed(tmp_path):
    parent = subprocess.Popen([sys.executable, str(ROOT / "tests" / "support" / "procs" / "api_parent.py"),
                               str(tmp_path / "events.sqlite")], stdout=subprocess.PIPE, text=True)
    try:
        info = json.loads(parent.stdout.readline())
        assert httpx.get(f"http://127.0.0.1:{info['port']}/api/v1/health", timeout=5.0).status_code == 200
        parent.send_signal(signal.SIGKILL)
        parent.wait(5.0)
        wait_for(lambda: not _alive(info["api_pid"]), 10.0, what="the orphaned API process to exit")
        with pytest.raises(httpx.ConnectError):
            httpx.get(f"http://127.0.0.1:{info['port']}/api/v1/health", timeout=2.0)
    finally:
        parent.kill()
        parent.wait(5.0)


def test_a_port_in_use_is_a_start_error_and_leaves_no_process(tmp_path):
    with socket.socket() as taken, real_service(tmp_path) as service:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        server = ApiProcess(service, ApiSettings(port=port), None)
        with pytest.raises(RuntimeError, match=str(port)):
            server.start()
        assert server.pid is not None and not _alive(server.pid)


def test_ready_fails_once_the_supervisor_stops_pushing_snapshots():
    fresh = Status(state="clear", inputs_fresh=True, inputs={"camera": InputStatus(0.01, 15.0, 3)},
                   events={"writable": True})
    assert readiness(replace(fresh, snapshot_age_s=0.05)).ready
    stale = readiness(replace(fresh, snapshot_age_s=SNAPSHOT_STALE_S + 0.5))
    assert not stale.ready and stale.reasons == ["supervisor_answering"]
    assert readiness(replace(fresh, snapshot_age_s=math.inf)).reasons == ["supervisor_answering"]  # none yet
    assert readiness(fresh).ready  # served in-process: no snapshot age, no such check

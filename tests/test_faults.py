"""Fault injection through the real nodes over DDS (issue 7): each fault asserts the output command and the
state within a bounded time, and an event in the SQLite log.

``deepspatial run`` runs in a child (``tests/procs/run_with_faults.py``: the real ``supervisor.run.run`` plus
two test-only hooks, SIGUSR1 ends the API's uvicorn thread and a flag file makes the detector raise), with
the navigation and base stand-ins as children (every command carries its sequence number, so each answer
is traced to its input). The test process is perception (tracks + odometry, the real tracker) for the
supervisor-only run, or a camera publisher child (synthetic RGB-D + odometry, switched by a mode topic)
feeds the one-process run with the real detector.

Covered elsewhere, not repeated here: the event log's disk full and read-only file (tests/test_durability.py,
a child serving the API: gating goes on, /health and /ready report the log), tracks stopping and a NaN
command (tests/test_supervisor_node.py).
"""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
rclpy = pytest.importorskip("rclpy")

from nav_msgs.msg import Odometry  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from supervisor import ros_io  # noqa: E402
from supervisor.config import Config  # noqa: E402
from tests.ros_harness import RosProcess, new_domain_id, ros_env, wait_until  # noqa: E402
from tests.test_supervisor_node import Driver, Records, _rows, _wait_rows  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RUN = str(ROOT / "tests" / "procs" / "run_with_faults.py")
SUP = Config().supervisor
SLACK_S = 0.35          # scheduling allowance on a shared, loaded 2-core machine
ZERO = [0.0] * 6


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _config(tmp_path: Path, port: int, **extra) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({"events": {"path": str(tmp_path / "events.sqlite")},
                                    "api": {"enabled": True, "port": port}, **extra}))
    return path


class OdomDriver(Driver):
    """The supervisor node test's perception driver, with odometry that can be switched off."""

    odom_on = True
    last_odom_s = None

    def _publish_odom(self) -> None:
        if self.odom_on:
            super()._publish_odom()
            self.last_odom_s = time.time()


def _status(port: int) -> dict:
    return httpx.get(f"http://127.0.0.1:{port}/api/v1/status", timeout=2.0).json()


def _traced_since(rec: Records, t0: float, n: int, what: str) -> list[dict]:
    return wait_until(lambda: (lambda o: o if len(o) >= n else None)(
        [o for o in rec.outputs(t0) if rec.seq(o) is not None]), 10.0, what=what)


def _spinners(n: int) -> list[subprocess.Popen]:
    """Busy processes at nice 0 beside the supervisor (CPU starvation)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _answered_in(rec: Records, t0: float, t1: float) -> tuple[list[int], list[int]]:
    """(sent, unanswered): the sequence numbers published in [t0, t1) and those with no traced answer."""
    sent = sorted(s for s, t in rec.inputs().items() if t0 <= t < t1)
    got = {rec.seq(o) for o in rec.outputs(t0)}
    return sent, [s for s in sent if s not in got]


def test_supervisor_faults_odometry_starvation_api_death_and_sigterm(tmp_path):
    """Supervisor only (the test is perception): odometry stops -> fault, zeros, an event, recovery; two
    spinning processes beside it -> every command still answered; the API thread dies -> gating goes on;
    SIGTERM -> zero last, the log flushed (every state change on the topic is a row) and closed."""
    db = tmp_path / "events.sqlite"
    port = _free_port()
    domain = new_domain_id()
    env = ros_env(domain)
    procs = {
        "supervisor": RosProcess([RUN, "--only", "supervisor", "--config", str(_config(tmp_path, port))], env,
                                 "supervisor"),
        "nav": RosProcess(["-m", "sim.ros_standins", "nav"], env, "nav"),
        "base": RosProcess(["-m", "sim.ros_standins", "base"], env, "base"),
    }
    drv = OdomDriver(domain)
    rec = Records(procs["nav"], procs["base"])
    spin = []
    try:
        _, clear = drv.state("clear", timeout_s=30.0)
        _traced_since(rec, clear["since_s"], 10, "10 commands passed")

        # odometry stops: fault within odom_timeout_s (+ a watchdog cycle), zeros, a fault row; then recovery
        drv.odom_on = False
        last = drv.last_odom_s
        i, fault = drv.state("fault", start=len(drv.states) - 1)
        late_s = fault["since_s"] - last
        print(f"last odometry -> fault: {late_s * 1e3:.0f} ms (timeout {SUP.odom_timeout_s} s)")
        assert SUP.odom_timeout_s <= late_s <= SUP.odom_timeout_s + SLACK_S, fault
        assert "odom" in fault["reason"], fault
        wait_until(lambda: len([o for o in rec.outputs(fault["since_s"] + 0.2) if o["v"] == ZERO]) >= 3, 5.0,
                   what="zeros while odometry is stale")
        assert rec.passed_while(fault["since_s"] + 0.2, time.time()) == []
        assert any("odom" in r["reason"] for r in _wait_rows(db, "fault"))
        assert _status(port)["state"] == "fault"
        drv.odom_on = True
        _, clear = drv.state("clear", start=i, timeout_s=10.0)
        _traced_since(rec, clear["since_s"], 5, "commands pass after odometry returns")

        # CPU starvation: two busy processes for 6 s; every command sent meanwhile is answered, traced
        n_states = len(drv.states)
        t0 = time.time()
        spin = _spinners(2)
        wait_until(lambda: time.time() > t0 + 6.0, 8.0, interval_s=0.1, what="6 s of starvation")
        for p in spin:
            p.kill()
            p.wait(5)
        t1 = time.time()
        wait_until(lambda: _answered_in(rec, t0, t1)[1] == [], 5.0, interval_s=0.1,
                   what=f"answers to the commands sent while starved: {_answered_in(rec, t0, t1)}")
        sent, _ = _answered_in(rec, t0, t1)
        assert len(sent) >= 0.7 * 6.0 * 20, f"the navigation stand-in sent only {len(sent)}"
        assert [s["state"] for s in drv.states[n_states:]] == [], "the state left clear under starvation"
        print(f"starved 6 s: {len(sent)} commands sent, all answered")

        # the API thread dies: the API is gone, the gate is not (passes traced; tracks stop -> fault, zeros)
        os.kill(procs["supervisor"].proc.pid, signal.SIGUSR1)
        line = procs["supervisor"].wait_for_line(lambda s: '"api_stopped"' in s, 15.0)
        assert json.loads(line)["alive"] is False
        with pytest.raises(httpx.HTTPError):
            _status(port)
        t_dead = time.time()
        _traced_since(rec, t_dead, 20, "commands pass after the API died")
        drv.tracks_on = False
        i, fault = drv.state("fault", start=len(drv.states) - 1)
        assert "perception stale" in fault["reason"]
        wait_until(lambda: any(o["v"] == ZERO for o in rec.outputs(fault["since_s"])), 5.0, what="zeros")
        drv.pipeline.reset()
        drv.tracks_on = True
        _, clear = drv.state("clear", start=i, timeout_s=10.0)
        _traced_since(rec, clear["since_s"], 5, "commands pass again")

        # SIGTERM: zero is the last word on cmd_vel, the process exits 0, the log is flushed and closed
        n_before = len(rec.outputs())
        assert procs["supervisor"].stop(signal.SIGTERM) == 0, procs["supervisor"].output()
        wait_until(lambda: len(rec.outputs()) > n_before and rec.outputs()[-1]["v"] == ZERO, 5.0,
                   what="a zero after SIGTERM")
        assert "event log closed" in procs["supervisor"].output()
    finally:
        for p in spin:
            p.kill()
        drv.close()
        for p in procs.values():
            p.stop()
    assert not Path(f"{db}-wal").exists() or Path(f"{db}-wal").stat().st_size == 0, "WAL not checkpointed"
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        conn.close()
    path = [(d["from"], d["to"]) for d in (json.loads(r["detail"]) for r in _rows(db, "transition"))]
    topic = [(s["from"], s["state"]) for s in drv.states if s["from"] is not None]
    assert path[-len(topic):] == topic, (path, topic)
    assert path.count(("clear", "fault")) >= 2, path

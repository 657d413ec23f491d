"""Fault injection through the real nodes over DDS (issue 7): each fault asserts the output command and the
state within a bounded time, and an event in the SQLite log.

``deepspatial run`` runs in a child (``tests/support/procs/run_with_faults.py``: the real ``deepspatial.run.run`` plus
two test-only hooks, SIGUSR1 kills the API process and a flag file makes the detector raise), with
the navigation and base stand-ins as children (every command carries its sequence number, so each answer
is traced to its input). The test process is perception (tracks + odometry, the real tracker) for the
supervisor-only run, or a camera publisher child (synthetic RGB-D + odometry, switched by a mode topic)
feeds the one-process run with the real detector.

Covered elsewhere, not repeated here: the event log's disk full and read-only file (tests/system/test_durability.py,
a child serving the API: gating goes on, /health and /ready report the log), tracks stopping and a NaN
command (tests/system/test_supervisor_node.py).
"""
from __future__ import annotations

import json
import math
import os
import signal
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

from std_msgs.msg import String  # noqa: E402

from supervisor.ros import ros_io  # noqa: E402
from supervisor.config import Config  # noqa: E402
from testbed.ros_harness import RosProcess, free_port, new_domain_id, ros_env, stale_age_s, wait_until  # noqa: E402
from tests.system.test_supervisor_node import Driver, Records, _rows, _wait_rows  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
RUN = str(ROOT / "tests" / "support" / "procs" / "run_with_faults.py")
SUP = Config().supervisor
SLACK_S = 1.0           # scheduling allowance: a 2-core machine with two CPU-bound jobs beside the test
ZERO = [0.0] * 6


def _config(tmp_path: Path, port: int, **extra) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({"events": {"path": str(tmp_path / "events.sqlite")},
                                    "api": {"enabled": True, "port": port}, **extra}))
    return path


class OdomDriver(Driver):
    """The supervisor node test's perception driver, with odometry that can be switched off."""

    odom_on = True

    def _publish_odom(self) -> None:
        if self.odom_on:
            super()._publish_odom()


def _status(port: int) -> dict:
    # 10 s: under a frame flood beside other tests the answer took over 2 s once (what is checked is its body)
    return httpx.get(f"http://127.0.0.1:{port}/api/v1/status", timeout=10.0).json()


def _traced_since(rec: Records, t0: float, n: int, what: str) -> list[dict]:
    return wait_until(lambda: (lambda o: o if len(o) >= n else None)(
        [o for o in rec.outputs(t0) if rec.seq(o) is not None]), 10.0, what=what)


def _spinners(n: int) -> list[subprocess.Popen]:
    """Busy processes at nice 0 beside the supervisor (CPU starvation)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _kill(spin: list[subprocess.Popen]) -> None:
    for p in spin:
        p.kill()
        p.wait(5)


def _teardown(spin: list[subprocess.Popen], drv, procs: dict[str, RosProcess]) -> None:
    """Whatever a case left running: spinners, the test's driver node, the graph's processes."""
    _kill(spin)
    drv.close()
    for p in procs.values():
        p.stop()


def _answered_in(rec: Records, t0: float, t1: float) -> tuple[list[int], list[int]]:
    """(sent, unanswered): the sequence numbers published in [t0, t1) and those with no traced answer."""
    sent = sorted(s for s, t in rec.inputs().items() if t0 <= t < t1)
    got = {rec.seq(o) for o in rec.outputs(t0)}
    return sent, [s for s in sent if s not in got]


def _stop_ends_with_zero(proc: RosProcess, rec: Records, sig: int) -> None:
    """Stop ``proc`` with ``sig``: it exits 0 and zero is the last word on cmd_vel."""
    n_before = len(rec.outputs())
    assert proc.stop(sig) == 0, proc.output()
    name = signal.Signals(sig).name
    wait_until(lambda: len(rec.outputs()) > n_before and rec.outputs()[-1]["v"] == ZERO, 5.0,
               what=f"a zero after {name}")


def test_supervisor_faults_odometry_starvation_api_death_and_sigterm(tmp_path):
    """Supervisor only (the test is perception): odometry stops -> fault, zeros, an event, recovery; two
    spinning processes beside it -> every command still answered; the API process is killed -> gating goes on
    and a new API process serves the same port;
    SIGTERM -> zero last, the log flushed (every state change on the topic is a row) and closed."""
    db = tmp_path / "events.sqlite"
    port = free_port()
    domain = new_domain_id()
    env = ros_env(domain)
    procs = {
        "supervisor": RosProcess([RUN, "--only", "supervisor", "--config",
                                  str(_config(tmp_path, port, ros={"diagnostics_period_s": 0.2}))], env, "supervisor"),
        "nav": RosProcess(["-m", "testbed.ros_standins", "nav"], env, "nav"),
        "base": RosProcess(["-m", "testbed.ros_standins", "base"], env, "base"),
    }
    drv = OdomDriver(domain)
    rec = Records(procs["nav"], procs["base"])
    spin = []
    try:
        _, clear = drv.state("clear", timeout_s=30.0)
        _traced_since(rec, clear["since_s"], 10, "10 commands passed")

        # odometry stops: fault within odom_timeout_s (+ a watchdog cycle), zeros, a fault row; then recovery
        drv.odom_on = False
        last = drv.last_odom_stamp_s   # the newest stamp sent
        i, fault = drv.state("fault", start=len(drv.states) - 1)
        late_s = fault["since_s"] - last
        # odometry is best effort: the age counts from the newest sample taken, which the reason reports
        age_s = stale_age_s(fault["reason"], "odometry")
        print(f"last odometry sent -> fault: {late_s * 1e3:.0f} ms; newest taken -> fault: {age_s * 1e3:.0f} ms "
              f"(timeout {SUP.odom_timeout_s} s)")
        assert SUP.odom_timeout_s <= age_s <= SUP.odom_timeout_s + SLACK_S, fault
        assert late_s <= SUP.odom_timeout_s + SLACK_S, fault
        # the sample it counted from was sent (no later than the last), and only a few were lost at 50 Hz
        assert -0.005 <= age_s - late_s <= 0.25, (age_s, late_s)
        wait_until(lambda: len([o for o in rec.outputs(fault["since_s"] + 0.2) if o["v"] == ZERO]) >= 3, 5.0,
                   what="zeros while odometry is stale")
        assert rec.passed_while(fault["since_s"] + 0.2, time.time()) == []
        _wait_rows(db, "fault", reason="odom")   # raises unless the row is written within 5 s
        assert _status(port)["state"] == "fault"
        drv.odom_on = True
        _, clear = drv.state("clear", start=i, timeout_s=10.0)
        _traced_since(rec, clear["since_s"], 5, "commands pass after odometry returns")

        # CPU starvation: two busy processes for 6 s; every command sent meanwhile is answered (traced while
        # the state is clear; a zero when this starved test process let perception go stale)
        t0 = time.time()
        spin = _spinners(2)
        wait_until(lambda: time.time() > t0 + 6.0, 8.0, interval_s=0.1, what="6 s of starvation")
        _kill(spin)
        t1 = time.time()
        sent = wait_until(lambda: _all_answered(drv, rec, t0, t1), 5.0, interval_s=0.1,
                          what=f"every command answered while starved: {_answered_in(rec, t0, t1)}")
        assert sent >= 0.7 * 6.0 * 20, f"the navigation stand-in sent only {sent}"
        print(f"starved 6 s: {sent} commands sent, all answered")
        _, clear = drv.state("clear", start=len(drv.states) - 1, timeout_s=10.0)

        # the API process dies (SIGKILL): the gate goes on (passes traced), /diagnostics WARNs while the API
        # is down, and a new API process serves the same port (tracks stop -> fault, zeros)
        assert any(d.get("api_running") == "True" and d.get("api_restarts") == "0" for d in drv.diagnostics)
        # the episode recorder's health rides along (its drops are counted there, tests/unit/supervisor/recording/test_recording.py floods it)
        assert all(d.get("recording_recordings_dropped") == "0" and "recording_frames_dropped" in d
                   for d in drv.diagnostics)
        n_diag = len(drv.diagnostics)
        os.kill(procs["supervisor"].proc.pid, signal.SIGUSR1)
        line = procs["supervisor"].wait_for_line(lambda s: '"api_stopped"' in s, 15.0)
        assert json.loads(line)["alive"] is False
        t_dead = time.time()
        _traced_since(rec, t_dead, 20, "commands pass after the API died")
        # 60 s: api/process.py gives a restarted API child RESTART_TIMEOUT_S = 30 s to come up on a loaded machine
        wait_until(lambda: any(d.get("api_restarts") == "1" and d.get("api_running") == "True"
                               for d in drv.diagnostics[n_diag:]), 60.0, what="api_restarts 1 in /diagnostics")
        assert any(d.get("api_running") == "False" for d in drv.diagnostics[n_diag:]), "no WARN while it was down"
        assert _status(port)["state"] == "clear"
        assert "restarting it" in procs["supervisor"].output()
        drv.tracks_on = False
        i, fault = drv.state("fault", start=len(drv.states) - 1)
        assert "perception stale" in fault["reason"]
        wait_until(lambda: any(o["v"] == ZERO for o in rec.outputs(fault["since_s"])), 5.0, what="zeros")
        drv.pipeline.reset()
        drv.tracks_on = True
        _, clear = drv.state("clear", start=i, timeout_s=10.0)
        _traced_since(rec, clear["since_s"], 5, "commands pass again")

        # SIGTERM: zero is the last word on cmd_vel, the process exits 0, the log is flushed and closed
        _stop_ends_with_zero(procs["supervisor"], rec, signal.SIGTERM)
        assert "event log closed" in procs["supervisor"].output()
    finally:
        _teardown(spin, drv, procs)
    assert not Path(f"{db}-wal").exists() or Path(f"{db}-wal").stat().st_size == 0, "WAL not checkpointed"
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        conn.close()
    path = [(d["from"], d["to"]) for d in (json.loads(r["detail"]) for r in _rows(db, "transition"))]
    topic = [(s["from"], s["state"]) for s in drv.states if s["from"] is not None]
    # the state topic keeps the last one (ros_io.STATE_QOS, depth 1): a subscriber starved here misses a change
    # that came and went, so every change it did receive is a row, in the same order
    rows = iter(path)
    assert topic and all(change in rows for change in topic), (path, topic)
    assert path.count(("clear", "fault")) >= 2, path


def test_event_log_disk_full_through_the_node_gating_goes_on_and_the_api_says_so(tmp_path):
    """``deepspatial run --only supervisor``; mid-run its event log can no longer grow (RLIMIT_FSIZE in the
    child): faults still zero the output and clear again, commands pass, /status and /ready report the log
    unwritable, and SIGTERM still ends with zero and exit 0."""
    db = tmp_path / "events.sqlite"
    port = free_port()
    domain = new_domain_id()
    env = ros_env(domain)
    procs = {
        "supervisor": RosProcess([RUN, "--only", "supervisor", "--config", str(_config(tmp_path, port))],
                                 ros_env(domain, DEEPSPATIAL_FAULT_DB=str(db)), "supervisor"),
        "nav": RosProcess(["-m", "testbed.ros_standins", "nav"], env, "nav"),
        "base": RosProcess(["-m", "testbed.ros_standins", "base"], env, "base"),
    }
    drv = Driver(domain)
    rec = Records(procs["nav"], procs["base"])
    try:
        _, clear = drv.state("clear", timeout_s=30.0)
        _traced_since(rec, clear["since_s"], 5, "commands pass")
        _wait_rows(db, "transition")
        assert _status(port)["events"]["writable"] is True
        os.kill(procs["supervisor"].proc.pid, signal.SIGUSR2)
        procs["supervisor"].wait_for_line(lambda s: '"disk_full"' in s, 10.0)
        for _ in range(3):   # each fault and recovery is two transitions and a fault row to write
            drv.tracks_on = False
            i, fault = drv.state("fault", start=len(drv.states) - 1)
            wait_until(lambda: any(o["v"] == ZERO for o in rec.outputs(fault["since_s"])), 5.0, what="zeros")
            drv.pipeline.reset()
            drv.tracks_on = True
            _, clear = drv.state("clear", start=i, timeout_s=10.0)
            _traced_since(rec, clear["since_s"], 3, "commands pass with the log full")
            if not _status(port)["events"]["writable"]:
                break
        st = _status(port)
        assert st["events"]["writable"] is False and st["events"]["last_error"], st["events"]
        ready = httpx.get(f"http://127.0.0.1:{port}/api/v1/ready", timeout=2.0)
        assert ready.status_code == 503 and ready.json()["checks"]["log_writable"] is False, ready.text
        print(f"log full: {st['events']['last_error']}; gating went on")
        _stop_ends_with_zero(procs["supervisor"], rec, signal.SIGTERM)
    finally:
        drv.close()
        for p in procs.values():
            p.stop()
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        conn.close()


class CameraDriver(Driver):
    """States (via Driver), plus the perception side's tracks topic and diagnostics, and the camera's mode."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, perception=False)
        self.tracks: list[tuple[float, dict]] = []     # (receive wall time, message)
        self.perc_diag: list[dict] = []
        n = self.node
        self.camera_mode = n.create_publisher(String, "/standin/camera_mode", ros_io.STATE_QOS)
        n.create_subscription(String, "/deepspatial/tracks",
                              lambda m: self._add(self.tracks, (time.time(), json.loads(m.data))), ros_io.DATA_QOS)

    def _on_diag(self, msg) -> None:
        super()._on_diag(msg)
        for s in msg.status:
            if s.name == "/deepspatial_perception":
                self._add(self.perc_diag, {kv.key: kv.value for kv in s.values} | {"_t": time.time()})

    def diag(self, key: str, default: str = "0") -> float:
        with self._lock:
            return float(self.perc_diag[-1].get(key, default)) if self.perc_diag else 0.0

    def diag_after(self, t: float, key: str, default: str = "0") -> float:
        """``key`` from the first perception diagnostics published after wall time ``t``."""
        def first():
            with self._lock:
                return next((d for d in self.perc_diag if d["_t"] > t), None)
        return float(wait_until(first, 5.0, what="perception diagnostics").get(key, default))

    def mode(self, name: str, camera: RosProcess, start: int) -> float:
        """Switch the camera publisher; returns the wall time it switched."""
        self.camera_mode.publish(String(data=name))
        line = camera.wait_for_line(lambda s: '"mode"' in s and f'"{name}"' in s, 5.0, start=start)
        return json.loads(line)["t"]


def _fault_then_clear(drv: CameraDriver, rec: Records, t_fault: float, what: str, undo) -> tuple[float, dict]:
    """The fault within perception/odometry timeout + slack of ``t_fault``, zeros meanwhile, then ``undo()``
    and clear again. Returns (reaction s, the fault message)."""
    i, fault = drv.state("fault", start=len(drv.states) - 1, timeout_s=20.0)  # the wait only; the reaction is bounded below
    react_s = fault["since_s"] - t_fault
    print(f"{what}: fault after {react_s * 1e3:.0f} ms ({fault['reason']})")
    assert react_s <= max(SUP.perception_timeout_s, SUP.odom_timeout_s) + 1.0 / 15 + SLACK_S, (what, fault)
    wait_until(lambda: any(o["v"] == ZERO for o in rec.outputs(fault["since_s"])), 5.0, what=f"zeros ({what})")
    undo()
    _, clear = drv.state("clear", start=i, timeout_s=20.0)
    assert rec.passed_while(fault["since_s"] + 0.1, clear["since_s"]) == [], what
    _traced_since(rec, clear["since_s"], 3, f"commands pass after {what}")
    return react_s, fault


def _max_speed(drv: CameraDriver, t0: float, t1: float) -> tuple[int, float]:
    """(tracks seen, the largest track speed) on the tracks topic received in [t0, t1)."""
    with drv._lock:
        tracks = [tr for t, m in drv.tracks if t0 <= t < t1 for tr in m["tracks"]]
    return len(tracks), max((tr["speed_mps"] for tr in tracks), default=0.0)


@pytest.mark.model
@pytest.mark.timeout(240)
def test_one_process_faults_detector_camera_depth_odometry_jumps_starvation_sigint(tmp_path):
    """``deepspatial run`` (perception + supervisor, the real detector) on synthetic RGB-D: the detector
    raises, depth stops, the camera stops, odometry stops -> fault in bounded time, zeros, an event, the API
    still serving, recovery; odometry teleports or the clock jumps back -> tracks reset, no phantom speed;
    two spinning processes per core -> every drop counted, every command answered; SIGINT -> zero."""
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (the detector model; make test sets it)")
    db = tmp_path / "events.sqlite"
    flag = tmp_path / "detector.fault"
    port = free_port()
    domain = new_domain_id()
    env = ros_env(domain)
    procs = {
        "supervisor": RosProcess([RUN, "--config", str(_config(tmp_path, port))],
                                 ros_env(domain, DEEPSPATIAL_FAULT_FILE=str(flag)), "run"),
        "nav": RosProcess(["-m", "testbed.ros_standins", "nav"], env, "nav"),
        "base": RosProcess(["-m", "testbed.ros_standins", "base"], env, "base"),
        "camera": RosProcess(["-m", "testbed.ros_camera_publisher", "--loop", "--duration", "300", "--person-speed",
                              "0.6", "--start-range", "7.0", "--end-range", "4.5", "--teleport-m", "0.5",
                              "--wait-subscribers", "90"],
                             env, "camera"),
    }
    drv = CameraDriver(domain)
    rec = Records(procs["nav"], procs["base"])
    cam = procs["camera"]
    spin = []
    reactions = {}
    try:
        _, clear = drv.state("clear", timeout_s=90.0)
        _traced_since(rec, clear["since_s"], 5, "commands pass")
        wait_until(lambda: _max_speed(drv, 0.0, math.inf)[0] >= 5, 20.0, what="the walking person tracked")

        # the detector raises (a model session failing mid-run): fault, zeros, the API serves, recovery
        flag.touch()
        t = time.time()
        reactions["detector raises"], fault = _fault_then_clear(
            drv, rec, t, "detector raises", lambda: (_check_api_in_fault(port), flag.unlink()))
        assert "perception stale" in fault["reason"]
        assert drv.diag("dropped.detector_failed") > 0

        # depth stops while colour goes on; the camera stops; odometry stops
        n = len(cam.lines)
        for mode in ("no_depth", "silent", "no_odom"):
            t = drv.mode(mode, cam, n)
            reactions[mode], _ = _fault_then_clear(drv, rec, t, mode, lambda: drv.mode("run", cam, n))
            n = len(cam.lines)
        assert drv.diag("dropped.unpaired") > 0
        kinds = [r["reason"] for r in _rows(db, "fault")]   # no odometry: frames cannot be placed, so
        assert len(kinds) >= 4 and all("stale" in k for k in kinds), kinds   # perception goes stale first

        # odometry teleports (+1 m), then the clock jumps back 30 s (a bag restart): tracks reset, no phantom
        resets = drv.diag("odometry_resets")
        for mode in ("teleport", "clock_back"):
            t = drv.mode(mode, cam, n)
            wait_until(lambda: drv.diag("odometry_resets") > resets, 10.0, what=f"an odometry reset ({mode})")
            resets = drv.diag("odometry_resets")
            wait_until(lambda: _max_speed(drv, t, math.inf)[0] >= 10, 15.0, what=f"tracks after {mode}")
            seen, fastest = _max_speed(drv, t, math.inf)
            print(f"{mode}: {seen} tracks after the jump, fastest {fastest:.2f} m/s")
            assert fastest < 2.0, (mode, fastest)   # the person walks at 0.6 m/s
            if mode == "clock_back":   # stamps 30 s old: perception and odometry are stale to the supervisor
                _fault_then_clear(drv, rec, t, mode, lambda: drv.mode("run", cam, n))
            else:
                drv.mode("run", cam, n)
            n = len(cam.lines)
        _, clear = drv.state("clear", start=len(drv.states) - 1, timeout_s=20.0)

        # CPU starvation (two busy processes per core, so the detector cannot keep 15 Hz): frames dropped and
        # counted, every command answered (traced while clear, else a zero)
        dropped = drv.diag_after(time.time(), "frames_dropped")
        t0 = time.time()
        spin = _spinners(2 * (os.cpu_count() or 1))
        wait_until(lambda: time.time() > t0 + 6.0, 8.0, interval_s=0.1, what="6 s of starvation")
        _kill(spin)
        t1 = time.time()
        # whether frames drop depends on the machine (a fast core keeps 15 Hz even so): what must hold is
        # that the node still reports, and every drop it makes is counted under a reason in /diagnostics
        after = drv.diag_after(t1, "frames_dropped")
        assert after >= dropped and sum(v for _, v in _diag_items(drv, "dropped.")) == after
        sent = wait_until(lambda: _all_answered(drv, rec, t0, t1), 5.0, interval_s=0.1,
                          what=f"every command answered while starved: {_answered_in(rec, t0, t1)}")
        print(f"starved 6 s: {sent} commands, all answered; frames dropped {dropped:.0f} -> {after:.0f}")

        # SIGINT: zero is the last word
        _stop_ends_with_zero(procs["supervisor"], rec, signal.SIGINT)
        assert "event log closed" in procs["supervisor"].output()
    finally:
        _teardown(spin, drv, procs)
    print("reaction times (fault injected -> fault state): "
          + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in reactions.items()))


def _diag_items(drv: CameraDriver, prefix: str) -> list[tuple[str, float]]:
    with drv._lock:
        last = dict(drv.perc_diag[-1]) if drv.perc_diag else {}
    return [(k, float(v)) for k, v in last.items() if k.startswith(prefix)]


def _check_api_in_fault(port: int) -> None:
    st = _status(port)
    assert st["state"] == "fault", st["state"]


def _all_answered(drv: CameraDriver, rec: Records, t0: float, t1: float):
    """The number of commands sent in [t0, t1) when each was answered: traced while the state was clear
    around it, else by a zero within 1 s; None while one is not (yet)."""
    with drv._lock:
        changes = [(s["since_s"], s["state"]) for s in drv.states]

    def state_at(t: float) -> str:
        return next((st for since, st in reversed(changes) if since <= t), "starting")

    outs = rec.outputs(t0)
    traced = {rec.seq(o) for o in outs}
    zeros = [o["t"] for o in outs if o["v"] == ZERO]
    sent = sorted((s, t) for s, t in rec.inputs().items() if t0 <= t < t1)
    for s, t in sent:
        clear = state_at(t - 0.1) == state_at(t + 0.5) == "clear"
        if clear and s not in traced:
            return None
        if not clear and s not in traced and not any(t <= z <= t + 1.0 for z in zeros):
            return None
    return len(sent)


@pytest.mark.model
@pytest.mark.timeout(180)
def test_a_frame_flood_over_dds_fills_the_recorder_drops_are_reported_and_commands_still_pass(tmp_path):
    """``deepspatial run`` (perception + supervisor) with a 30 Hz camera and the recorder told to keep every
    frame in a buffer of two: frames are refused and counted in ``/diagnostics`` and ``/status``, the buffer's
    bound holds, and every command the navigation stand-in sends meanwhile is answered. (The person walks
    8.5 -> 7 m, beyond ``camera.max_range_m``: the state stays clear, so each answer is traced to its input.
    The write queue and the disk quota under a flood are tests/unit/supervisor/recording/test_recording.py's, in-process.)"""
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (the detector model; make test sets it)")
    port = free_port()
    domain = new_domain_id()
    env = ros_env(domain)
    frame_mb = 320 * 240 * 3 / 2**20   # one frame as the recorder keeps it (downscaled to 320 px wide)
    recording = {"frame_hz": 30.0, "buffer_mb": round(2.5 * frame_mb, 3), "before_s": 10.0}
    procs = {
        "supervisor": RosProcess(["-m", "deepspatial.cli", "run", "--config",
                                  str(_config(tmp_path, port, recording=recording,
                                              ros={"diagnostics_period_s": 0.5}))], env, "run"),
        "nav": RosProcess(["-m", "testbed.ros_standins", "nav"], env, "nav"),
        "base": RosProcess(["-m", "testbed.ros_standins", "base"], env, "base"),
        "camera": RosProcess(["-m", "testbed.ros_camera_publisher", "--rate", "30", "--loop", "--duration", "300",
                              "--person-speed", "0.5", "--start-range", "8.5", "--end-range", "7.0",
                              "--wait-subscribers", "90"], env, "camera"),
    }
    drv = Driver(domain, perception=False)
    rec = Records(procs["nav"], procs["base"])
    try:
        _, clear = drv.state("clear", timeout_s=90.0)
        _traced_since(rec, clear["since_s"], 5, "commands pass")
        t0 = time.time()
        dropped = wait_until(lambda: time.time() > t0 + 6.0 and next(
            (int(d["recording_frames_dropped"]) for d in reversed(drv.diagnostics)
             if int(d.get("recording_frames_dropped", 0)) >= 30), None), 40.0,
            what="6 s of flood and 30 frames dropped by the recorder in /diagnostics")
        status = _status(port)["recordings"]
        assert status["frames_dropped"] >= dropped and status["buffer_mb"] <= recording["buffer_mb"], status
        assert all(float(d["recording_buffer_mb"]) <= recording["buffer_mb"] for d in drv.diagnostics
                   if "recording_buffer_mb" in d)
        t1 = time.time()

        def answered():
            """Every input is answered: traced to its own output, superseded (the command topic keeps the last
            5: a process stalled for five periods loses the oldest, and a newer command is answered within 0.5 s
            of this one's publish, as tests/system/test_load.py counts it), or (should a busy machine let
            perception go stale for a moment) by one of the zeros published meanwhile, which carry no sequence."""
            sent, untraced = _answered_in(rec, t0, t1)
            published = rec.inputs()
            answered_at = {rec.seq(o): o["t"] for o in rec.outputs(t0) if rec.seq(o) is not None}
            untraced = [s for s in untraced if not any(
                k > s and published[s] <= t <= published[s] + 0.5 for k, t in answered_at.items())]
            zeros = [o for o in rec.outputs(t0) if rec.seq(o) is None and o["t"] <= t1 + 0.5]
            return len(sent) if sent and len(untraced) <= len(zeros) else None

        sent = wait_until(answered, 5.0, interval_s=0.1,
                          what=f"every command answered during the flood: {_answered_in(rec, t0, t1)[1]}; states "
                               f"{[(st['state'], round(st['since_s'] - t0, 2)) for st in drv.states]}")
        assert sent >= 0.5 * (t1 - t0) * 20, f"the navigation stand-in sent only {sent} in {t1 - t0:.1f} s"
        print(f"recorder flood over DDS: {status['frames_dropped']} frames refused, buffer {status['buffer_mb']} MB "
              f"(bound {recording['buffer_mb']}), {sent} commands sent in {t1 - t0:.1f} s, all answered")
    finally:
        drv.close()
        for p in procs.values():
            p.stop()

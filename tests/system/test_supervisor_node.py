"""The supervisor node through a real DDS graph, every part in its own process.

Children: the supervisor (``deepspatial run --only supervisor``, a temporary config, API off), a stand-in
navigation stack publishing commands at 20 Hz and a stand-in base recording ``cmd_vel``
(``testbed.ros_standins``). This test process is the perception side: it runs the real tracker and predictor
on a scripted person and publishes the tracks JSON at 15 Hz plus odometry at 50 Hz, and it listens to
the state, alert and diagnostics topics. Every command the navigation stand-in sends carries its sequence
number in ``linear.x`` (``vx + seq * 1e-6``), so each output is traced to the input it answers and the
gating checks are causal (which input got which answer), not guesses about timing. One supervisor process
serves cases (a)-(f) in order, as a real robot would meet them.
"""
from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import threading
import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from perception import codec  # noqa: E402
from perception.types import RobotState, Token, Box  # noqa: E402
from testbed.ros_standins import SEQ_STEP  # noqa: E402
from supervisor.ros import ros_io  # noqa: E402
from supervisor.config import Config  # noqa: E402
from supervisor.perception_factory import build_pipeline  # noqa: E402
from testbed.ros_harness import BackgroundNode, RosProcess, new_domain_id, ros_env, wait_until  # noqa: E402
from testbed.fake_robot import STATE_LOG_QOS  # noqa: E402

VX, WZ = 0.3, 0.1
CYCLE_S = 0.05          # the navigation stand-in's period (20 Hz)
SLACK_S = 0.25          # scheduling allowance on a shared, loaded machine (2 cores, several engineers)


def _person(x: float, y: float, t: float) -> Token:
    return Token("person", 0.9, Box(320, 240, 80, 200), t, position_cam=(y, 0.0, x), position=(x, y, 0.9),
                 hist_peak=120, hist_sum=1.0, valid_points=50)


class Driver:
    """The test's own node: perception (tracks + odometry) out; state, alerts, diagnostics in."""

    def __init__(self, domain: int, perception: bool = True) -> None:
        self._bg = BackgroundNode("test_driver", domain)
        self.node = self._bg.node
        self.pipeline = build_pipeline(Config())
        self.scene = lambda t: []      # t -> tokens of this frame
        self.tracks_on = True
        self.last_tracks_s = None
        self.last_odom_stamp_s = None
        self.states: list[dict] = []
        self.alerts: list[dict] = []
        self.diagnostics: list[dict] = []
        self._lock = threading.Lock()
        n = self.node
        self.tracks_pub = n.create_publisher(String, "/deepspatial/tracks", ros_io.DATA_QOS)
        self.odom_pub = n.create_publisher(Odometry, "/odom", ros_io.DATA_QOS)
        self.mode_pub = n.create_publisher(String, "/standin/nav_mode", ros_io.STATE_QOS)
        n.create_subscription(String, "/deepspatial/state", lambda m: self._add(self.states, json.loads(m.data)),
                              STATE_LOG_QOS)
        n.create_subscription(String, "/deepspatial/collision_alert",
                              lambda m: self._add(self.alerts, json.loads(m.data)), ros_io.DATA_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, ros_io.DATA_QOS)
        if perception:
            n.create_timer(1 / 15, self._publish_tracks)
            n.create_timer(0.02, self._publish_odom)

    def _add(self, lst: list, item) -> None:
        with self._lock:
            lst.append(item)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == "/deepspatial_supervisor":
                self._add(self.diagnostics, {kv.key: kv.value for kv in s.values})

    def _publish_tracks(self) -> None:
        if not self.tracks_on:
            return
        t = time.time()
        frame = self.pipeline.step(self.scene(t), t, RobotState(0.0, 0.0, 0.0, 0.0, 0.0, t))
        self.tracks_pub.publish(String(data=json.dumps(codec.encode_frame(frame))))
        self.last_tracks_s = t

    def _publish_odom(self) -> None:
        m = Odometry()
        self.last_odom_stamp_s = time.time()   # what the supervisor's odometry age is measured from
        ros_io.s_to_stamp(self.last_odom_stamp_s, m.header.stamp)
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        m.pose.pose.orientation.w = 1.0
        self.odom_pub.publish(m)

    def nav_mode(self, mode: str) -> None:
        self.mode_pub.publish(String(data=mode))

    def state(self, name: str, start: int = 0, timeout_s: float = 10.0) -> tuple[int, dict]:
        """The first state message at index >= ``start`` named ``name``: (index, message)."""
        def find():
            with self._lock:
                for i in range(start, len(self.states)):
                    if self.states[i]["state"] == name:
                        return i, self.states[i]
            return None
        return wait_until(find, timeout_s, what=f"state {name!r}; seen {[s['state'] for s in self.states]}")

    def close(self) -> None:
        self._bg.close()


class Records:
    """The stand-ins' output, parsed: inputs by seq (publish time) and outputs (receive time, values)."""

    def __init__(self, nav: RosProcess, base: RosProcess) -> None:
        self.nav, self.base = nav, base

    @staticmethod
    def _json(lines):
        for line in list(lines):
            if line.startswith("{"):
                yield json.loads(line)

    def inputs(self) -> dict[int, float]:
        return {d["pub"]: d["t"] for d in self._json(self.nav.lines) if "pub" in d}

    def outputs(self, since_s: float = -math.inf) -> list[dict]:
        return [d for d in self._json(self.base.lines) if "v" in d and d["t"] >= since_s]

    def since_first_pass(self, since_s: float) -> list[dict]:
        """Outputs from the first traced (passed) one received after ``since_s``: before the navigation
        stand-in's first command arrives, the watchdog rightly publishes zeros."""
        outs = self.outputs(since_s)
        first = next((i for i, o in enumerate(outs) if self.seq(o) is not None), len(outs))
        return outs[first:]

    @staticmethod
    def seq(out: dict) -> int | None:
        """The input an output answers (None for a zero, which carries no sequence)."""
        x = out["v"][0]
        if x == 0.0 or not math.isfinite(x):
            return None
        return round((x - VX) / SEQ_STEP)

    def passed_while(self, t0: float, t1: float) -> list[dict]:
        """Non-zero outputs answering an input published at or after ``t0`` and received by ``t1``.

        Such an answer was decided inside [t0, t1] (after its input was sent, before it arrived), so in a
        window where the supervisor must output zero this list must be empty.
        """
        pub = self.inputs()
        return [o for o in self.outputs() if self.seq(o) is not None and pub.get(self.seq(o), -math.inf) >= t0
                and o["t"] <= t1]


def _config(tmp_path: Path, stamped: bool = False) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({"events": {"path": str(tmp_path / "events.sqlite")},
                                    "api": {"enabled": False},
                                    "ros": {"cmd_in_stamped": stamped, "cmd_out_stamped": stamped}}))
    return path


def _start(tmp_path: Path, stamped: bool = False, only: tuple[str, ...] = ("--only", "supervisor")):
    domain = new_domain_id()
    env = ros_env(domain)
    flag = ["--stamped"] if stamped else []
    procs = {
        "supervisor": RosProcess(["-m", "deepspatial.cli", "run", *only, "--no-api",
                                  "--config", str(_config(tmp_path, stamped))], env, "supervisor"),
        "nav": RosProcess(["-m", "testbed.ros_standins", "nav", *flag], env, "nav"),
        "base": RosProcess(["-m", "testbed.ros_standins", "base", *flag], env, "base"),
    }
    return domain, procs


def _stop_all(procs) -> None:
    for p in procs.values():
        p.stop()


def _rows(db: Path, kind: str) -> list[sqlite3.Row]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    conn.row_factory = sqlite3.Row
    try:
        return conn.execute("SELECT * FROM events WHERE kind = ? ORDER BY id", (kind,)).fetchall()
    finally:
        conn.close()


def _wait_rows(db: Path, kind: str, n: int = 1, timeout_s: float = 5.0, reason: str = "") -> list[sqlite3.Row]:
    """At least ``n`` rows of ``kind`` whose reason contains ``reason``, once the writer has them (it is
    asynchronous: an earlier row of the same kind may already be there while the one awaited is queued)."""
    def enough():
        try:
            rows = [r for r in _rows(db, kind) if reason in (r["reason"] or "")]
        except sqlite3.OperationalError:   # the file or table is not there yet
            return None
        return rows if len(rows) >= n else None
    return wait_until(enough, timeout_s, interval_s=0.05, what=f"{n} {kind!r} row(s) with {reason!r} in {db}")


def test_supervisor_gates_a_live_graph(tmp_path):
    db = tmp_path / "events.sqlite"
    sup_cfg = Config().supervisor
    domain, procs = _start(tmp_path)
    drv = Driver(domain)
    rec = Records(procs["nav"], procs["base"])
    try:
        # start-up: starting (zero) until perception and odometry are fresh, then clear
        _, clear = drv.state("clear", timeout_s=30.0)

        # (a) no objects: every command passes unchanged (traced to its own input); malformed tracks
        # messages in between are counted, not fatal (one at a time: the decoder keeps only the newest
        # message, so a burst would count the superseded one as dropped, not as malformed)
        # A bad message the decoder had no time for before the next good one (15 Hz) is superseded, not
        # malformed: on a busy machine that happens, so each kind is sent again until one is decoded.
        for bad, error in (("{not json", "JSONDecodeError"), (json.dumps({"stamp_s": "soon", "tracks": []}), "")):
            before = max([int(d["malformed_tracks"]) for d in drv.diagnostics] or [0])

            def counted(bad=bad, error=error, before=before):
                seen = [d for d in drv.diagnostics if int(d["malformed_tracks"]) > before]
                if seen and error in seen[-1]["last_problem"]:
                    return True
                drv.tracks_pub.publish(String(data=bad))
                return False
            wait_until(counted, 15.0, interval_s=0.5, what=f"{bad!r} counted as malformed_tracks in /diagnostics")
        wait_until(lambda: len(rec.since_first_pass(clear["since_s"])) >= 20, 10.0, what="20 outputs in clear")
        inputs = rec.inputs()
        for out in rec.since_first_pass(clear["since_s"])[:20]:
            s = rec.seq(out)
            assert s in inputs, out
            assert out["v"] == [VX + s * SEQ_STEP, 0.0, 0.0, 0.0, 0.0, WZ]
        assert drv.states[-1]["state"] == "clear"

        # (f) a NaN command: zero out, one command event; the next good command passes again
        t_nan = time.time()
        drv.nav_mode("nan")
        wait_until(lambda: sum(1 for o in rec.outputs(t_nan) if o["v"] == [0.0] * 6) >= 3, 5.0,
                   what="zeros answering NaN commands")
        drv.nav_mode("run")
        t_run = time.time()
        wait_until(lambda: any(rec.seq(o) is not None for o in rec.outputs(t_run)), 5.0, what="pass again")
        assert all(all(math.isfinite(v) for v in o["v"]) for o in rec.outputs())
        command_rows = _wait_rows(db, "command")
        assert "non-finite" in command_rows[0]["reason"]

        # (b) a person heading for the robot: stop; every input sent after the decision is answered zero
        drv.pipeline.reset()
        t0 = time.time()
        drv.scene = lambda t: [_person(4.0 - 1.0 * (t - t0), 0.0, t)]
        i_stop, stopped = drv.state("stopped", start=len(drv.states) - 1)
        t_stop = stopped["since_s"]
        x_turn = 4.0 - 1.0 * (time.time() - t0)
        t1 = time.time()
        drv.scene = lambda t: [_person(x_turn, 1.0 * (t - t1), t)]   # (c) turns away, perpendicular
        first_zero = wait_until(lambda: next((o for o in rec.outputs(t_stop) if o["v"] == [0.0] * 6), None),
                                5.0, what="a zero after the stop")
        print(f"stop decided -> first zero at the base: {(first_zero['t'] - t_stop) * 1e3:.1f} ms")
        assert first_zero["t"] - t_stop <= CYCLE_S + SLACK_S
        alert = wait_until(lambda: drv.alerts and drv.alerts[0], 5.0, what="a collision alert")
        assert alert["class_name"] == "person" and alert["decision"] == "stop"

        # (c) resume only after the hold: holding, then clear no sooner than resume_hold_s later
        i_hold, holding = drv.state("holding", start=i_stop)
        _, clear2 = drv.state("clear", start=i_hold, timeout_s=10.0)
        assert clear2["since_s"] - holding["since_s"] >= sup_cfg.resume_hold_s - 1e-6
        assert rec.passed_while(t_stop, clear2["since_s"]) == []
        wait_until(lambda: any(rec.seq(o) is not None for o in rec.outputs(clear2["since_s"])), 5.0,
                   what="commands pass after the hold")
        episodes = _wait_rows(db, "collision")
        assert {r["track_id"] for r in episodes} == {alert["track_id"]}
        keys = [(r["track_id"], r["horizon_s"]) for r in episodes]
        assert len(keys) == len(set(keys)), "one episode per (track, horizon)"
        snaps = [json.loads(r["snapshot"]) for r in episodes if r["snapshot"]]
        assert snaps and snaps[0]["odom"] and snaps[0]["commands"], "the stop episode keeps its navigation data"

        # (d) tracks stop arriving: fault within perception_timeout_s + one cycle of the last message
        drv.scene = lambda t: []
        drv.tracks_on = False
        last = drv.last_tracks_s
        _, fault = drv.state("fault", start=len(drv.states) - 1)
        late_s = fault["since_s"] - last
        print(f"last tracks -> fault: {late_s * 1e3:.1f} ms (timeout {sup_cfg.perception_timeout_s} s)")
        assert sup_cfg.perception_timeout_s <= late_s <= sup_cfg.perception_timeout_s + CYCLE_S + SLACK_S
        assert "perception stale" in fault["reason"]
        _wait_rows(db, "fault", reason="perception stale")
        t_back = time.time() + 0.5
        wait_until(lambda: time.time() > t_back and any(o["v"] == [0.0] * 6 for o in rec.outputs(fault["since_s"])),
                   5.0, what="zeros while in fault")
        assert rec.passed_while(fault["since_s"], time.time()) == []
        drv.pipeline.reset()
        drv.tracks_on = True
        _, clear3 = drv.state("clear", start=len(drv.states) - 1, timeout_s=10.0)

        # (e) the navigation stack goes silent: the watchdog publishes zeros after cmd_timeout_s
        wait_until(lambda: any(rec.seq(o) is not None for o in rec.outputs(clear3["since_s"])), 5.0,
                   what="commands pass after the fault")
        drv.nav_mode("silent")
        procs["nav"].wait_for_line(lambda s: '"mode": "silent"' in s, 5.0)
        last_pub = max(rec.inputs().values())
        wait_until(lambda: len(rec.outputs(last_pub + sup_cfg.cmd_timeout_s)) >= 5, 5.0,
                   what="watchdog zeros")
        assert all(o["v"] == [0.0] * 6 for o in rec.outputs(last_pub + sup_cfg.cmd_timeout_s))

        # shutdown: the last word on cmd_vel is zero, and the log is flushed and closed
        drv.nav_mode("run")
        t_run = time.time()
        wait_until(lambda: any(rec.seq(o) is not None for o in rec.outputs(t_run)), 5.0, what="pass again")
        n_before = len(rec.outputs())
        assert procs["supervisor"].stop() == 0, procs["supervisor"].output()
        wait_until(lambda: len(rec.outputs()) > n_before and rec.outputs()[-1]["v"] == [0.0] * 6, 5.0,
                   what="a zero after SIGINT")
        assert "event log closed" in procs["supervisor"].output()
    finally:
        drv.close()
        _stop_all(procs)
    episodes = _rows(db, "collision")
    assert episodes and all(r["open"] == 0 and r["end_s"] is not None for r in episodes)
    transitions = [json.loads(r["detail"]) for r in _rows(db, "transition")]
    path = [(d["from"], d["to"]) for d in transitions]
    # the first edge leaves starting for clear, or, on a loaded machine where an input was late at start-up
    # (seen once: starting -> fault -> holding -> clear), for fault; the rest of the path is the scene's
    assert path[0] in (("starting", "clear"), ("starting", "fault")), path
    for edge in [("clear", "stopped"), ("stopped", "holding"), ("holding", "clear"), ("clear", "fault")]:
        assert edge in path, path


def test_twist_stamped_passes_with_its_header_zeros_carry_a_fresh_stamp_and_sigterm_stops(tmp_path):
    domain, procs = _start(tmp_path, stamped=True)
    drv = Driver(domain)
    rec = Records(procs["nav"], procs["base"])
    try:
        _, clear = drv.state("clear", timeout_s=30.0)
        wait_until(lambda: len(rec.since_first_pass(clear["since_s"])) >= 10, 10.0, what="10 stamped outputs")
        inputs = rec.inputs()
        for out in rec.since_first_pass(clear["since_s"])[:10]:
            s = rec.seq(out)
            assert s is not None, (out, drv.states)
            assert out["v"] == [VX + s * SEQ_STEP, 0.0, 0.0, 0.0, 0.0, WZ]
            assert out["stamp"] == pytest.approx(inputs[s], abs=1e-6)   # the input's own header
        drv.nav_mode("silent")
        procs["nav"].wait_for_line(lambda s: '"mode": "silent"' in s, 5.0)
        last_pub = max(rec.inputs().values())
        zeros = wait_until(lambda: (lambda z: z if len(z) >= 3 else None)(rec.outputs(last_pub + 0.5)), 5.0,
                           what="stamped watchdog zeros")
        assert all(z["v"] == [0.0] * 6 and z["stamp"] > last_pub for z in zeros)
        assert procs["supervisor"].stop(signal.SIGTERM) == 0, procs["supervisor"].output()
        assert "event log closed" in procs["supervisor"].output()
    finally:
        drv.close()
        _stop_all(procs)


@pytest.mark.model
@pytest.mark.parametrize("split", [False, True], ids=["one-process", "two-processes"])
def test_perception_stops_the_robot_for_a_person_walking_at_it(tmp_path, split):
    """``deepspatial run`` on synthetic RGB-D, detector -> tracker -> gate: perception in the supervisor's
    process, or (the Jetson + NUC split) ``--only perception`` and ``--only supervisor`` over the tracks topic."""
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (the detector model; make test sets it)")
    db = tmp_path / "events.sqlite"
    domain, procs = _start(tmp_path, only=("--only", "supervisor") if split else ())
    if split:
        procs["perception"] = RosProcess(["-m", "deepspatial.cli", "run", "--only", "perception", "--no-api",
                                          "--config", str(tmp_path / "config.yaml")], ros_env(domain), "perception")
    procs["camera"] = RosProcess(["-m", "testbed.ros_camera_publisher", "--person-speed", "1.0", "--end-range",
                                  "2.0", "--wait-subscribers", "60"], ros_env(domain), "camera")
    drv = Driver(domain, perception=False)
    rec = Records(procs["nav"], procs["base"])
    try:
        _, stopped = drv.state("stopped", timeout_s=60.0)
        assert "person" in stopped["reason"], stopped
        wait_until(lambda: any(o["v"] == [0.0] * 6 for o in rec.outputs(stopped["since_s"])), 5.0,
                   what="a zero after the stop")
        assert rec.passed_while(stopped["since_s"], time.time()) == []
        episodes = _wait_rows(db, "collision")
        assert episodes[0]["class_name"] == "person"
        assert procs["supervisor"].stop() == 0, procs["supervisor"].output()
    finally:
        drv.close()
        _stop_all(procs)

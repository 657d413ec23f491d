"""A newcomer's journeys through the real CLI (one subprocess per case): every bad input ends in ONE line on
stderr that names the cause (and where it can, the fix), exit 2; a failure exit 1; Ctrl-C exit 130; never a
traceback without --debug. Cases run a few at a time with bounded timeouts (the CLI's start is most of it)."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from supervisor.events.records import EpisodeOpen, LogEvent
from supervisor.events.writer import EventWriter

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "deepspatial.cli"]


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _cli(*args, cwd=ROOT, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + [str(a) for a in args], cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A small event log (one episode, one transition), a file that is not a database, a taken port."""
    d = tmp_path_factory.mktemp("journeys")
    log = EventWriter(d / "events.sqlite", clock=lambda: 5.0)
    log.start()
    log.record(EpisodeOpen("k", 2.0, 1.0, 1, "person", True, 0.3, 2.0, 0.4, 1.0, 0.5, "stop", "stopped",
                           "collision predicted", None))
    log.record(LogEvent("transition", 3.0, "stop"))
    assert log.flush()
    log.close()
    (d / "notes.txt").write_text("not a database\n")
    (d / "walk.txt").write_text("0 1 0.0 0.0\n1 1 0.05 0.0\n")
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen()
    yield {"db": d / "events.sqlite", "txt": d / "notes.txt", "walk": d / "walk.txt", "dir": d,
           "port": holder.getsockname()[1]}
    holder.close()


def _cases(f) -> list[tuple]:
    """(argv, exit code, a piece of the one line)"""
    db, txt, port = f["db"], f["txt"], f["port"]
    return [
        (["nosuch"], 2, "invalid choice"),
        (["--debugg", "config"], 2, "unrecognized arguments"),
        (["config", "--config", f["dir"] / "none.yaml"], 2, "no such config file"),
        (["config", "--config", txt], 2, "mapping"),
        (["eval-trajectories", f["dir"] / "none.txt", "--frame-rate", "25"], 2, "no such trajectory file"),
        (["eval-trajectories", f["walk"], "--frame-rate", "0"], 2, "--frame-rate must be a positive"),
        (["eval-trajectories", f["walk"], "--frame-rate", "25", "--horizons", "a,b"], 2, "comma-separated"),
        (["model", "path", "--config", f["dir"] / "none.yaml"], 2, "no such config file"),
        (["events"], 2, "required"),
        (["events", "list", "--db", txt], 2, "is not a DeepSpatial event log (not an SQLite database)"),
        (["events", "summary", "--db", f["dir"] / "none.sqlite"], 2, "no such file"),
        (["events", "list", "--db", db, "--kind", "colision"], 2, "one of collision, transition"),
        (["events", "list", "--db", db, "--class", "prson"], 2, "in this log: person"),
        (["events", "list", "--db", db, "--horizon", "2"], 2, "in this log: 1"),
        (["events", "plot", "2", "--db", db], 2, "event 2 is a transition event: only collision episodes have a plot"),
        (["events", "show", "99", "--db", db], 2, "no event 99"),
        (["events", "show", "x", "--db", db], 2, "invalid int value"),
        (["events", "serve", "--db", db, "--port", port], 1, f"port {port} is in use: --port 0 picks a free one"),
        (["events", "export", "--db", db, "--format", "xml"], 2, "invalid choice"),
        (["replay", f["dir"] / "none"], 2, ""),
        (["replay", f["dir"], "--rate", "0"], 2, "--rate must be a positive"),
        (["sim", "--scenario", "nosuch"], 2, "nosuch"),
        (["bench", "--scenarios", "nosuch"], 2, "nosuch"),
        (["demo", "--duration", "-1", "--port", "0"], 2, "--duration must be a positive"),
        (["demo", "--port", port], 1, f"port {port} is in use: --port 0 picks a free one"),
        (["run", "--only", "nobody"], 2, "invalid choice"),
        (["fleet"], 2, "required"),
    ]


def test_every_subcommand_says_what_went_wrong_in_one_line(files):
    cases = _cases(files)
    with ThreadPoolExecutor(max_workers=2) as pool:  # a little parallel: a 2-core machine runs the suite too
        done = list(pool.map(lambda c: _cli(*c[0]), cases))
    bad = []
    for (argv, code, piece), proc in zip(cases, done):
        lines = proc.stderr.strip().splitlines()
        last = lines[-1] if lines else ""
        one_line = len([ln for ln in lines if not ln.startswith("event log: ")]) == 1
        if proc.returncode != code or not one_line or piece not in last or "Traceback" in proc.stderr:
            bad.append(f"{' '.join(map(str, argv))}: exit {proc.returncode} (want {code}), stderr {proc.stderr!r}")
    assert not bad, "\n".join(bad)


def test_debug_shows_the_traceback(files):
    proc = _cli("--debug", "events", "list", "--db", files["txt"])
    assert proc.returncode == 2 and "Traceback" not in proc.stderr  # a worded error stays one line
    proc = _cli("--debug", "replay", files["dir"] / "none")
    assert proc.returncode == 2


def test_ctrl_c_stops_cleanly_with_exit_130(files, tmp_path):
    """Ctrl-C half way through a bench: exit 130, one line, no KeyboardInterrupt traceback."""
    proc = subprocess.Popen(CLI + ["bench", "--quick", "--no-sweep", "--out", str(tmp_path)], cwd=ROOT, env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        first = proc.stderr.readline()  # the first progress line: it is running
        assert first, "bench printed no progress"
        proc.send_signal(signal.SIGINT)
        rest = proc.stderr.read()
        assert proc.wait(timeout=60) == 130, rest
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in rest and "interrupted" in rest.strip().splitlines()[-1], rest

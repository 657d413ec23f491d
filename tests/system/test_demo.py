"""`deepspatial demo`: the whole service on the simulated robot, as a user runs it (a subprocess), with the
dashboard's API queried over real HTTP while it runs; and a missing model fails with the fetch hint."""
import json
import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
_SCRIPT = Path(sys.executable).parent / "deepspatial"
CLI = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "deepspatial.cli"]


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    env.update(extra)
    return env


@pytest.mark.model
def test_a_ten_second_demo_logs_the_head_on_and_turning_person_and_nothing_for_the_chair(tmp_path):
    model = os.environ.get("DEEPSPATIAL_MODEL")
    if not model:
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    proc = subprocess.Popen(CLI + ["demo", "--duration", "10", "--port", "0", "--runs-dir", str(tmp_path)], cwd=ROOT,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, status = [], {}
    try:
        for line in proc.stdout:  # up to the dashboard address: the API is up from here on
            lines.append(line)
            m = re.match(r"dashboard: (http://127\.0\.0\.1:\d+)/", line)
            if m:
                url = m.group(1)
                break
        else:
            pytest.fail("no dashboard address printed:\n" + "".join(lines))
        rest = []
        reader = threading.Thread(target=lambda: rest.extend(proc.stdout), daemon=True)
        reader.start()
        r = httpx.get(url + "/api/v1/status", timeout=5.0)
        assert r.status_code == 200
        status = r.json()
        assert httpx.get(url + "/", timeout=5.0).status_code == 200  # the dashboard page
        assert proc.wait(timeout=120) == 0
        reader.join(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = "".join(lines + rest)
    assert status["state"] in {"starting", "clear", "stopped", "holding", "slowing"}
    assert re.search(r"t +\d+\.\d s +state \w+ +tracks", out), out  # the live status line
    assert "predicted-collision episode(s)" in out and "deepspatial events summary --db" in out
    summary_path = Path(re.search(r"run summary: (\S+)", out).group(1))
    summary = json.loads(summary_path.read_text())
    by_actor = summary["episodes_by_actor"]
    assert by_actor.get("turner", 0) >= 1 and by_actor.get("walker", 0) >= 1, out
    assert summary["track_frames_by_actor"].get("chair", 0) >= 50, out  # the chair was in view and tracked...
    assert by_actor.get("chair", 0) == 0, out  # ...and, static, must read still and never fire
    assert summary["metrics"]["collisions"] == 0 and summary["frames"] >= 80
    db = Path(summary["events_db"])
    assert db.is_file() and db.parent.parent == tmp_path
    review = subprocess.run(CLI + ["events", "summary", "--db", str(db), "--format", "json"], cwd=ROOT, env=_env(),
                            capture_output=True, text=True, timeout=60)
    rows = json.loads(review.stdout)
    assert sum(r["count"] for r in rows) == sum(by_actor.values()) >= 2


def test_without_a_model_the_demo_says_how_to_fetch_one(tmp_path):
    env = _env(DEEPSPATIAL_MODEL=str(tmp_path / "missing.onnx"), XDG_CACHE_HOME=str(tmp_path / "cache"),
               HOME=str(tmp_path))
    r = subprocess.run(CLI + ["demo", "--duration", "1", "--port", "0", "--runs-dir", str(tmp_path / "runs")],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "deepspatial model fetch" in r.stderr and "missing.onnx" in r.stderr
    assert not (tmp_path / "runs").exists()  # it failed before starting anything


def test_tracks_are_attributed_to_the_actor_they_followed_most_often():
    from types import SimpleNamespace

    from sim.demo import TrackAttribution
    from sim.world.actors import PathActor, StaticObject

    walker = PathActor("walker", "person", [[0.0, 5.0, 0.0], [10.0, -5.0, 0.0]])  # (0, 0) at t = 5 s
    attribution = TrackAttribution([StaticObject("chair", "chair", (0.0, 2.0)), walker])
    for t_s in (4.8, 5.0, 5.2):
        attribution.observe([SimpleNamespace(id=1, position=(0.0, 1.9)), SimpleNamespace(id=2, position=(0.1, 0.3)),
                             SimpleNamespace(id=3, position=(8.0, 8.0))], t_s)
    assert [attribution.actor_of(i) for i in (1, 2, 3, 4, None)] == ["chair", "walker", None, None, None]


def test_the_status_line_is_rewritten_on_a_terminal_and_rate_limited_otherwise():
    import io

    from sim.demo import StatusLine

    plain, tty = io.StringIO(), io.StringIO()
    a, b = StatusLine(plain, tty=False, period_s=2.0), StatusLine(tty, tty=True)
    for now in (0.0, 0.5, 1.0, 2.5, 3.0):
        for line in (a, b):
            if line.due(now):
                line.update(now, f"t {now}")
    b.finish()
    assert plain.getvalue() == "t 0.0\nt 2.5\n"
    assert tty.getvalue() == "\rt 0.0\rt 0.5\rt 1.0\rt 2.5\rt 3.0\n"


@pytest.mark.model
def test_a_thirty_second_demo_leaves_one_recording_per_episode_covering_its_window(tmp_path):
    """`make demo DURATION=30` (unpaced here): every episode references an MCAP file that mcap-ros2-support's
    decoder (not rosbags, which wrote the CDR) reads, with frames, odometry, commands and markers around it."""
    from collections import defaultdict

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from supervisor.config import RecordingConfig
    from supervisor.events.reader import EventReader

    if not os.environ.get("DEEPSPATIAL_MODEL"):
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    r = subprocess.run(CLI + ["demo", "--duration", "30", "--fast", "--port", "0", "--runs-dir", str(tmp_path)],
                       cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    summary = json.loads(Path(re.search(r"run summary: (\S+)", r.stdout).group(1)).read_text())
    episodes = EventReader(summary["events_db"]).query(kind="collision", limit=1000)
    assert len(episodes) >= 2 and summary["recording_health"]["recordings_dropped"] == 0
    assert len({e["recording"] for e in episodes}) == len(episodes)  # one recording per episode
    window = RecordingConfig()
    for e in episodes:
        path = Path(e["recording"])
        assert path.is_file(), e
        stamps = defaultdict(list)
        with open(path, "rb") as f:
            for schema, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                    .iter_decoded_messages():
                stamps[schema.name, channel.topic].append(message.log_time / 1e9)
        kinds = {k[0] for k in stamps}
        assert {"sensor_msgs/msg/CompressedImage", "nav_msgs/msg/Odometry", "geometry_msgs/msg/Twist",
                "visualization_msgs/msg/MarkerArray"} <= kinds, (e["id"], sorted(stamps))
        assert {t for _, t in stamps if _ == "geometry_msgs/msg/Twist"} == {"/cmd_vel_smoothed", "/cmd_vel"}
        lo = max(0.3, e["start_s"] - window.before_s)            # the run starts at 0 s
        hi = min(summary["simulated_s"] - 0.3, e["start_s"] + window.after_s)
        for key, ts in stamps.items():
            if key[1] == "/deepspatial/state":
                continue
            slack = 1.0 / window.frame_hz + 0.15 if key[0].endswith("CompressedImage") else 0.25
            assert min(ts) <= lo + slack and max(ts) >= hi - slack, (e["id"], key, min(ts), max(ts), lo, hi)

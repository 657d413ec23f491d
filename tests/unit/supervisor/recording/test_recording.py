"""The episode recorder: what one episode's MCAP holds (read back by decoders other than the writer's), and a
flood of frames that the writer cannot keep up with (commands still answered at once, drops counted, quota held)."""
import statistics
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from perception.types import OdomSample
from supervisor.build import build_service
from supervisor.config import Config, merge
from supervisor.gate import Command
from supervisor.recording.messages import TYPESTORE
from supervisor.recording.null import NullRecorder
from testbed.decision_fakes import forecast, robot, track

CMD = Command(0.3, 0.0, 0.0, 0.0, 0.0, 0.1)
T0 = 1000.0
QUOTA_MB = 6.0  # one flood recording (about 4.5 MB: the 32 MB buffer of 320x240 noise frames) fits, two do not


class Clock:
    def __init__(self):
        self.t = T0

    def __call__(self):
        return self.t


def _service(tmp_path, below_floor_quota_mb=None, **recording):
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}, "recording": recording})
    if below_floor_quota_mb is not None:   # the config's floor is 16 MB; the eviction is tested at a test's size
        cfg = cfg.model_copy(update={"recording": cfg.recording.model_copy(update={"quota_mb": below_floor_quota_mb})})
    clock = Clock()
    svc = build_service(cfg, clock=clock)
    svc.start()
    return svc, clock


def _drive(svc, clock, seconds, *, collide_at=(), frame=lambda t: np.full((48, 64, 3), 90, np.uint8),
           frame_every=2, new_track_per_episode=False, on_cmd=None):
    """Odometry and commands at 20 Hz, perception and frames at 10 Hz; a track on a collision course appears
    at each time in ``collide_at`` (for 1 s), otherwise the scene is empty."""
    for i in range(int(round(seconds / 0.05))):
        clock.t = round(clock.t + 0.05, 6)
        now = clock.t
        svc.on_odom(OdomSample(now, 0.1 * (now - T0), 0.0, 0.0, 0.1, 0.0))
        if i % frame_every == 0:
            svc.on_image(now, frame(now))
        if i % 2 == 0:
            r = robot(x=0.1 * (now - T0), v=0.1, stamp=now)
            tracks = [track(tid=(k + 1) if new_track_per_episode else 1, pos=(r.x + 0.55, 0.0), stamp=now)
                      for k, t in enumerate(collide_at) if t <= now - T0 < t + 1.0]
            svc.on_frame(tracks, [forecast(t, r) for t in tracks], r, now)
        t0 = time.perf_counter()
        svc.on_command(CMD, now)
        if on_cmd is not None:
            on_cmd(time.perf_counter() - t0)
        svc.tick(now)


def test_an_episode_is_recorded_from_before_it_to_after_it_and_reads_back_with_other_decoders(tmp_path):
    svc, clock = _service(tmp_path, before_s=4.0, after_s=3.0, frame_hz=2.0)
    _drive(svc, clock, 20.0, collide_at=(10.0,))
    assert svc.recorder.flush(10.0)
    svc.close()
    episodes = svc.history.query(kind="collision", limit=100)
    assert episodes and all(e["recording"] for e in episodes)
    paths = {e["recording"] for e in episodes}
    assert len(episodes) >= 2 and len(paths) == len(episodes)  # one file per episode, even at one moment
    path = Path(sorted(paths)[0])
    assert path.is_file() and path.parent == tmp_path / "ev_recordings"
    opened = min(e["start_s"] for e in episodes)

    stamps, types = defaultdict(list), {}
    with open(path, "rb") as f:  # mcap-ros2-support's own CDR decoder, not rosbags'
        for schema, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            stamps[channel.topic].append(message.log_time / 1e9)
            types[channel.topic] = schema.name
            if channel.topic.endswith("/compressed"):
                assert msg.format == "jpeg" and bytes(msg.data[:2]) == b"\xff\xd8"
    assert types == {"/camera/camera/color/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
                     "/odom": "nav_msgs/msg/Odometry", "/cmd_vel_smoothed": "geometry_msgs/msg/Twist",
                     "/cmd_vel": "geometry_msgs/msg/Twist", "/deepspatial/markers": "visualization_msgs/msg/MarkerArray",
                     "/deepspatial/tracks": "std_msgs/msg/String", "/deepspatial/state": "std_msgs/msg/String"}
    for topic, ts in stamps.items():
        if topic == "/deepspatial/state":
            continue
        slack = 0.55 if topic.endswith("/compressed") else 0.11  # one sample period
        assert min(ts) <= opened - 4.0 + slack and max(ts) >= opened + 3.0 - slack, topic
        assert min(ts) >= opened - 4.0 - 1e-6 and max(ts) <= opened + 3.0 + 1e-6, topic
    frames = stamps["/camera/camera/color/image_raw/compressed"]
    assert 12 <= len(frames) <= 16  # 2 Hz over 7 s, not the 10 Hz offered

    with AnyReader([path], default_typestore=TYPESTORE) as reader:  # and rosbags reads the same file
        cmd_out = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                   if c.topic == "/cmd_vel"]
        markers = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                   if c.topic == "/deepspatial/markers"]
    assert any(abs(c.linear.x - 0.3) < 1e-9 for c in cmd_out) and any(c.linear.x == 0.0 for c in cmd_out)
    assert any(mk.ns.startswith("prediction_") for arr in markers for mk in arr.markers)
    assert any(mk.ns.startswith("collision_") for arr in markers for mk in arr.markers)


def test_a_flood_of_frames_never_holds_a_command_and_drops_are_counted_within_the_quota(tmp_path):
    rng = np.random.default_rng(0)
    noise = [rng.integers(0, 255, (480, 640, 3), dtype=np.uint8) for _ in range(4)]  # JPEG's worst case
    svc, clock = _service(tmp_path, before_s=10.0, after_s=0.5, frame_hz=30.0, frame_width_px=320,
                          jpeg_quality=95, queue_size=1, below_floor_quota_mb=QUOTA_MB, buffer_mb=32.0)
    waits = []
    _drive(svc, clock, 30.0, collide_at=tuple(float(t) for t in range(11, 29, 2)), frame_every=1,
           frame=lambda t: noise[int(t * 20) % 4], new_track_per_episode=True, on_cmd=waits.append)
    health = svc.status().recordings
    svc.close(timeout_s=60.0)
    after = svc.recorder.health()
    assert health["recordings_dropped"] >= 1, health  # the writer could not keep up, and said so
    assert after["recordings_written"] >= 1 and after["write_errors"] == 0, after
    files = list((tmp_path / "ev_recordings").glob("*.mcap"))
    assert files and sum(f.stat().st_size for f in files) <= QUOTA_MB * 2**20  # the quota held...
    assert after["recordings_evicted"] >= 1 and len(files) < after["recordings_written"]  # ...oldest out
    assert health["frames_dropped"] >= 1  # the ring buffer's bound held too
    # the gate never waited for the recorder: its time per command is the gate's, not a JPEG's or a file's
    waits.sort()
    p99 = waits[int(0.99 * len(waits))]
    print(f"on_command under the flood: median {statistics.median(waits) * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms, "
          f"max {waits[-1] * 1e3:.2f} ms; recorder {after}")
    # generous for a shared 2-core machine (measured quiet: p99 4-7 ms, max 9-13 ms; see the README); a gate
    # that waited for an encode or a write would take a whole recording's time (seconds) for one command
    assert p99 < 0.05 and waits[-1] < 1.0, (statistics.median(waits), p99, waits[-1])


def test_recording_can_be_switched_off(tmp_path):
    svc, clock = _service(tmp_path, enabled=False)
    _drive(svc, clock, 3.0, collide_at=(1.0,))
    svc.close()
    assert isinstance(svc.recorder, NullRecorder) and svc.status().recordings == {"enabled": False}
    episodes = svc.history.query(kind="collision", limit=100)
    assert episodes and all(e["recording"] is None for e in episodes)
    assert not (tmp_path / "ev_recordings").exists()
    stop = next(e for e in episodes if e["decision"] == "stop")  # the snapshot is kept without a recorder
    assert svc.history.get(stop["id"])["snapshot"]["odom"]


def _cli(*args):
    from deepspatial.cli import main

    return main(list(args))


def test_events_plot_draws_the_episode_and_export_copies_its_recording(tmp_path, capsys):
    svc, clock = _service(tmp_path, before_s=4.0, after_s=3.0)
    _drive(svc, clock, 12.0, collide_at=(6.0,))
    svc.close()
    row = svc.history.query(kind="collision", limit=100)[0]
    db = str(tmp_path / "ev.sqlite")
    png = tmp_path / "event.png"
    assert _cli("events", "plot", str(row["id"]), "--db", db, "-o", str(png)) == 0
    out = capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert "recording: 1 track(s)" in out and "forecast point(s)" in out, out  # the one object, from the file
    from supervisor.recording.plot import plot_episode
    from supervisor.recording.reading import read_recording

    drawn = plot_episode(svc.history.get(row["id"]), read_recording(row["recording"]), tmp_path / "again.png")
    assert drawn["tracks"] == [1] and drawn["forecasts"] == 3 and drawn["source"] == "recording"  # 1, 3, 5 s
    # without its recording (the quota took it) the snapshot still draws the path and the speeds
    Path(row["recording"]).unlink()
    assert _cli("events", "plot", str(row["id"]), "--db", db, "-o", str(png)) == 0
    assert "snapshot: 0 track(s)" in capsys.readouterr().out and png.stat().st_size > 10_000
    # export: mcap (none left now), and CSV carries the snapshot, list shows ISO 8601 times
    assert _cli("events", "export", "--format", "mcap", "--id", str(row["id"]), "--db", db,
                "-o", str(tmp_path / "out")) == 1
    assert _cli("events", "export", "--format", "csv", "--kind", "collision", "--db", db) == 0
    import csv
    import io
    import json

    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert rows and all(json.loads(r["snapshot"])["odom"] for r in rows if r["decision"] == "stop")
    assert _cli("events", "list", "--kind", "collision", "--db", db) == 0
    assert "t+1006.050 s" in capsys.readouterr().out  # T0 + 6 s on a simulated clock, not 1970-01-01


def test_events_export_mcap_copies_each_recording_once(tmp_path, capsys):
    svc, clock = _service(tmp_path, before_s=2.0, after_s=1.0)
    _drive(svc, clock, 12.0, collide_at=(3.0, 8.0))
    svc.close()
    episodes = svc.history.query(kind="collision", limit=100)
    recordings = {e["recording"] for e in episodes}
    assert len(recordings) == len(episodes) >= 2  # one file per episode
    assert _cli("events", "export", "--format", "mcap", "--db", str(tmp_path / "ev.sqlite"),
                "-o", str(tmp_path / "out")) == 0
    copied = sorted((tmp_path / "out").glob("*.mcap"))
    assert len(copied) == len(recordings) and {c.name.split("-", 2)[2] for c in copied} == {Path(r).name for r in recordings}

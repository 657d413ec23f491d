"""The gate's added latency across processes: command publish -> gated command received, through the
supervisor node, against a plain relay node (cmd_vel_smoothed -> cmd_vel, nothing else) in the same run.

    python -m benchmarks.gate_latency [--seconds 20] [--rate 50] [--perception auto|inprocess|topic]
                                      [--executor split|multi] [--detector-threads N]

Target: the supervisor's median within 0.5 ms of the relay's, its p99 <= 5 ms, while perception runs at
15 Hz in the supervisor's process. ``inprocess`` (the default when DEEPSPATIAL_MODEL is set) runs
``deepspatial run`` exactly as deployed, perception node + supervisor node in one MultiThreadedExecutor,
fed 15 Hz synthetic RGB-D frames of a person walking slowly at the robot (``testbed.ros_camera_publisher``;
the person never comes close enough to stop it). ``topic`` runs ``deepspatial run --only supervisor`` and
this process publishes 15 Hz tracks messages and 50 Hz odometry instead (no detector anywhere).

This process alternates one command to the supervisor and one to the relay (``--rate`` Hz each, 1/(2 rate)
apart) and times each from just before ``publish`` to its callback here (perf_counter, both ends in this
process), so both paths pay the same DDS hops and the same executor costs at this end. Each command's
``linear.x`` carries its id; a command the supervisor zeroed (it was not clear) counts as ``zeroed``, not as
a latency. Prints one JSON object: both paths' median / p99 / max / n, the load average seen, the
perception rate the perception node reported, and whether the targets held.

``--recording-flood`` (topic mode) measures the gate in one run, with the same supervisor process and
config (two cameras, ``recording.isolation: process``), while a publisher process sends ``--flood-rate`` Hz
``--flood-width`` x ``--flood-height`` noise images on every camera throughout (the recorder process
receives them and keeps ``recording.frame_hz``). Without episodes, then the flood, an episode opening every
``--flood-episode-s`` (a person 0.3 m ahead for one tracks message, so each is a new episode and the gate is
clear again the next cycle; commands zeroed meanwhile are not timed), so the recorder JPEG-encodes and writes
a recording per episode; then without again once the flood's last recordings are written. ``--cycles K``
repeats flood and without K times: each condition is timed for ``--seconds`` in all, the first and last parts
without half as long as the others, and each condition's parts are pooled, so a drift of the host's speed over
the run weighs on both sides alike. ``--recorder-niced-only`` runs the recorder process at nice 10 without
SCHED_IDLE (``recording.idle_priority: false``). Prints both measurements (and each part's), the
supervisor's p50 / p99 differences (target: p50 within +0.2 ms, p99 within +1 ms) and the same less the
relay's own differences (what the host's load did to a path that does nothing, in the same moments).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds.xml"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", str(ROOT / ".ros_log"))

from testbed.ros_harness import BackgroundNode, RosProcess, new_domain_id, ros_env, wait_until

BASE_X = 0.1
ID_STEP = 1e-6


def _stats(xs_ms: list[float]) -> dict:
    if not xs_ms:
        return {"n": 0, "p10_ms": None, "median_ms": None, "p90_ms": None, "p99_ms": None, "max_ms": None}
    a = np.asarray(xs_ms)
    return {"n": int(a.size), "p10_ms": round(float(np.percentile(a, 10)), 3),
            "median_ms": round(float(np.median(a)), 3), "p90_ms": round(float(np.percentile(a, 90)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3), "max_ms": round(float(a.max()), 3)}


class Bench:
    """This process's node: both command paths, the state and diagnostics, and (topic mode) perception."""

    def __init__(self, domain: int, feed_tracks: bool, flood_episode_s: float = 1.0,
                 cameras: tuple[str, ...] = ("front",)) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from std_msgs.msg import String

        from supervisor.ros import ros_io

        self.Twist, self.String, self.Odometry, self.ros_io = Twist, String, Odometry, ros_io
        self._bg = BackgroundNode("gate_latency_bench", domain)
        n = self.node = self._bg.node
        self.sent: dict[tuple[str, int], float] = {}
        self.lat_ms: dict[str, list[float]] = {"supervisor": [], "relay": []}
        self.zeroed = 0
        self.first_id = 0   # answers to earlier ids (the warm-up) are not timed
        self.next_id = 0    # the next command's id (--recording-flood measures twice)
        self.state = None
        self.perception_hz: list[float] = []
        self.recording: dict[str, str] = {}   # the supervisor's latest recording_* diagnostics
        self.flood = False                    # episodes: a person close ahead every flood_episode_s
        self.flood_episode_s = flood_episode_s
        self.episodes = 0
        self._last_episode_s = 0.0
        self.cameras, self._frames = cameras, 0
        self._lock = threading.Lock()
        q = ros_io.COMMAND_QOS
        self.pub = {"supervisor": n.create_publisher(Twist, "cmd_vel_smoothed", q),
                    "relay": n.create_publisher(Twist, "bench/relay_in", q)}
        n.create_subscription(Twist, "cmd_vel", lambda m: self._got("supervisor", m), q)
        n.create_subscription(Twist, "bench/relay_out", lambda m: self._got("relay", m), q)
        n.create_subscription(String, "/deepspatial/state", self._on_state, ros_io.STATE_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, ros_io.DATA_QOS)
        if feed_tracks:
            self.tracks_pub = n.create_publisher(String, "/deepspatial/tracks", ros_io.DATA_QOS)
            self.odom_pub = n.create_publisher(Odometry, "/odom", ros_io.DATA_QOS)
            n.create_timer(1 / 15, self._tracks)
            n.create_timer(0.02, self._odom)

    def _got(self, path: str, msg) -> None:
        t = time.perf_counter()
        if msg.linear.x == 0.0:
            if path == "supervisor":
                with self._lock:
                    self.zeroed += 1   # a zero answer (or a watchdog zero): no id to time
            return
        key = (path, round((msg.linear.x - BASE_X) / ID_STEP))
        with self._lock:
            t0 = self.sent.pop(key, None)
            if t0 is not None and key[1] >= self.first_id:
                self.lat_ms[path].append((t - t0) * 1e3)

    def _on_state(self, msg) -> None:
        self.state = json.loads(msg.data)["state"]

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            if s.name == "/deepspatial_supervisor":
                self.recording = {kv.key: kv.value for kv in s.values if kv.key.startswith("recording_")}
            if s.name == "/deepspatial_perception":
                for kv in s.values:
                    if kv.key == "frame_rate_hz":
                        self.perception_hz.append(float(kv.value))

    def _tracks(self) -> None:
        t = time.time()
        tracks = []
        if self.flood and t - self._last_episode_s >= self.flood_episode_s:
            self._last_episode_s = t
            self.episodes += 1
            tracks = [_close_person(self.episodes, t)]
        # each message one camera's view, in turn, facing every way between them: the ground all round is seen
        # (coverage checks every command, and passes it), as with cameras that watch every way the robot goes
        k, n = self._frames, len(self.cameras)
        self._frames += 1
        view = {"camera": self.cameras[k % n], "stamp_s": t, "x": 0.0, "y": 0.0, "yaw": 2 * math.pi * (k % n) / n,
                "half_fov_rad": math.pi, "range_m": 6.0}
        body = {"stamp_s": t, "frame_id": "odom", "tracks": tracks, "forecasts": [], "timings_ms": {},
                "robot": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v_mps": 0.0, "w_radps": 0.0, "stamp_s": t}, "view": view}
        self.tracks_pub.publish(self.String(data=json.dumps(body)))

    def _odom(self) -> None:
        m = self.Odometry()
        self.ros_io.s_to_stamp(time.time(), m.header.stamp)
        m.pose.pose.orientation.w = 1.0
        self.odom_pub.publish(m)

    def send(self, path: str, i: int) -> None:
        m = self.Twist()
        m.linear.x = BASE_X + i * ID_STEP
        m.angular.z = 0.2
        with self._lock:
            self.sent[(path, i)] = time.perf_counter()
        self.pub[path].publish(m)

    def close(self) -> None:
        self._bg.close()


def _close_person(track_id: int, t: float) -> dict:
    """A person standing 0.3 m ahead (inside collision.threshold_m): a collision now, one episode."""
    from perception.codec import encode
    from perception.types import Track, TrackState

    return encode(Track(id=track_id, class_name="person", dynamic=True, alive=True, state=TrackState.CONFIRMED,
                        position=(0.3, 0.0), velocity=(0.0, 0.0), accel=(0.0, 0.0),
                        covariance=(0.01, 0.0, 0.0, 0.01), hits=10, misses=0, age_s=1.0, last_stamp_s=t))


FLOOD_TOPIC = "bench/flood"   # "on" / "off": the image publisher's switch


def publish_images(topics: list[str], width: int, height: int, rate_hz: float) -> int:
    """The flood's camera process: noise images on every topic at ``rate_hz`` while the switch is on."""
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from supervisor.ros import ros_io

    bg = BackgroundNode("gate_latency_cameras", int(os.environ["ROS_DOMAIN_ID"]))
    rng = np.random.default_rng(1)
    pictures = [rng.integers(0, 255, (height, width, 3), dtype=np.uint8) for _ in range(4)]
    msgs = []
    for pic in pictures:
        m = Image()
        ros_io.numpy_to_image(pic, "rgb8", m)
        msgs.append(m)
    pubs = [bg.node.create_publisher(Image, t, ros_io.SENSOR_QOS) for t in topics]
    on = threading.Event()
    bg.node.create_subscription(String, FLOOD_TOPIC, lambda m: on.set() if m.data == "on" else on.clear(),
                                ros_io.STATE_QOS)
    k = [0]

    def tick() -> None:
        if not on.is_set():
            return
        k[0] += 1
        m = msgs[k[0] % len(msgs)]
        ros_io.s_to_stamp(time.time(), m.header.stamp)
        for pub in pubs:
            pub.publish(m)

    bg.node.create_timer(1.0 / rate_hz, tick)
    print("publishing", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        bg.close()
    return 0


def _measure(bench: Bench, rate_hz: float, warmup_s: float, seconds: float) -> dict:
    """Alternate commands to the supervisor and the relay for ``warmup_s`` + ``seconds``; both paths' stats."""
    period = 1.0 / rate_hz
    start = bench.next_id   # ids go on across measurements: a late answer is never taken for a new one
    n_warm, n = int(warmup_s * rate_hz), int(seconds * rate_hz)
    load0 = os.getloadavg()
    t_next = time.perf_counter()
    for j in range(n_warm + n):
        i = start + j
        if j == n_warm:
            with bench._lock:
                bench.lat_ms = {"supervisor": [], "relay": []}
                bench.zeroed, bench.first_id = 0, i
        for k, path in enumerate(("supervisor", "relay")):
            t_due = t_next + k * period / 2
            while (left := t_due - time.perf_counter()) > 0:
                time.sleep(left)
            bench.send(path, i)
        t_next += period
    time.sleep(0.2)   # let the last answers arrive (not part of any figure)
    load1 = os.getloadavg()
    with bench._lock:
        bench.next_id = start + n_warm + n
        return {"supervisor": _stats(bench.lat_ms["supervisor"]), "relay": _stats(bench.lat_ms["relay"]),
                "zeroed": bench.zeroed, "sent_per_path": n,
                "loadavg_1min_before_after": [round(load0[0], 2), round(load1[0], 2)],
                "_lat_ms": {k: list(v) for k, v in bench.lat_ms.items()}}


def _pooled(parts: list[dict]) -> dict:
    """Several measurements of one condition as one: their latencies pooled, their counts added."""
    lat = {k: [x for m in parts for x in m["_lat_ms"][k]] for k in ("supervisor", "relay")}
    return {"supervisor": _stats(lat["supervisor"]), "relay": _stats(lat["relay"]),
            "zeroed": sum(m["zeroed"] for m in parts), "sent_per_path": sum(m["sent_per_path"] for m in parts),
            "loadavg_1min_before_after": [x for m in parts for x in m["loadavg_1min_before_after"]],
            "segments": [{k: m[k] for k in ("supervisor", "relay")} for m in parts], "_lat_ms": lat}


def _flood_config(n_cameras: int, idle_priority: bool) -> dict:
    cams = {f"cam{i}": {"color_topic": f"bench/cam{i}/color", "depth_topic": f"bench/cam{i}/depth",
                        "camera_info_topic": f"bench/cam{i}/camera_info"} for i in range(n_cameras)}
    return {"cameras": cams, "recording": {"isolation": "process", "frame_hz": 10.0, "buffer_mb": 256.0,
                                           "idle_priority": idle_priority},
            # each episode's stop lasts one tracks cycle: the gate is clear again the next one
            "supervisor": {"resume_hold_s": 0.0, "release_cycles": 1}}


def _flood_run(bench: Bench, args, procs: dict, after_s: float) -> dict:
    """Without, then with the recording flood (see the module docstring)."""
    from std_msgs.msg import String

    from supervisor.ros import ros_io

    switch = bench.node.create_publisher(String, FLOOD_TOPIC, ros_io.STATE_QOS)
    switch.publish(String(data="on"))   # the cameras run in both measurements, as on a robot
    # without / with / without / ... / without, --cycles times with, the first and last without half as long
    # as the others: the host's drift over the run falls on both alike. Each part after a warm-up: the first
    # recordings are being written (after_s after their episode) before a with part is timed, the last
    # episodes' recordings are written before a without part is (and the first commands after start-up run
    # slower)
    warm, part_s = max(args.warmup, after_s + 2.0), args.seconds / args.cycles
    parts: dict[bool, list[dict]] = {False: [], True: []}
    written, first = 0, int(bench.recording.get("recording_recordings_written", 0))
    for k in range(2 * args.cycles + 1):
        bench.flood = k % 2 == 1
        last = int(bench.recording.get("recording_recordings_written", 0))
        parts[bench.flood].append(_measure(bench, args.rate, warm, part_s / (2 if k in (0, 2 * args.cycles) else 1)))
        if bench.flood:
            written += int(bench.recording.get("recording_recordings_written", 0)) - last
    bench.flood = False
    without, with_flood = _pooled(parts[False]), _pooled(parts[True])
    switch.publish(String(data="off"))
    time.sleep(1.0)
    rec = dict(bench.recording)
    sup0, sup1 = without["supervisor"], with_flood["supervisor"]
    out = {"without_flood": without, "with_flood": with_flood, "episodes_opened": bench.episodes,
           "recordings_written_during_flood": written,
           "recordings_written_in_all": int(rec.get("recording_recordings_written", 0)) - first,
           "recorder": {k[len("recording_"):]: v for k, v in rec.items() if k.split("_", 1)[1] in (
               "frames_received", "frames_dropped", "recordings_dropped", "write_errors", "process_running",
               "buffer_mb")},
           "recorder_idle_priority": not args.recorder_niced_only,
           "flood": {"cameras": args.flood_cameras, "image": f"{args.flood_width}x{args.flood_height}",
                     "rate_hz": args.flood_rate, "episode_every_s": args.flood_episode_s}}
    if sup0["n"] and sup1["n"]:
        d50 = round(sup1["median_ms"] - sup0["median_ms"], 3)
        d99 = round(sup1["p99_ms"] - sup0["p99_ms"], 3)
        r50 = round(with_flood["relay"]["median_ms"] - without["relay"]["median_ms"], 3)
        r99 = round(with_flood["relay"]["p99_ms"] - without["relay"]["p99_ms"], 3)
        out["difference_ms"] = {"p50": d50, "p99": d99, "relay_p50": r50, "relay_p99": r99}
        # the relay is timed in the same moments: what the host's load did to both paths, taken out
        out["difference_less_the_relays_ms"] = {"p50": round(d50 - r50, 3), "p99": round(d99 - r99, 3)}
        out["targets_met"] = {"p50_within_0.2ms": d50 <= 0.2, "p99_within_1ms": d99 <= 1.0}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="measuring time")
    p.add_argument("--rate", type=float, default=50.0, help="commands per second on each path")
    p.add_argument("--perception", choices=["auto", "inprocess", "topic"], default="auto")
    p.add_argument("--warmup", type=float, default=2.0, help="s of commands before measuring")
    p.add_argument("--executor", choices=["split", "multi"], default="split",
                   help="in-process: one single-threaded executor per node, or one MultiThreadedExecutor")
    p.add_argument("--detector-threads", type=int, default=None,
                   help="detector.intra_op_threads for the supervisor's process (default: the config's)")
    p.add_argument("--recording-flood", action="store_true",
                   help="measure without and with a recording flood (topic mode; see the module docstring)")
    p.add_argument("--flood-cameras", type=int, default=2)
    p.add_argument("--flood-rate", type=float, default=30.0, help="images per second on every camera")
    p.add_argument("--flood-width", type=int, default=640)
    p.add_argument("--flood-height", type=int, default=480)
    p.add_argument("--cycles", type=int, default=1,
                   help="--recording-flood: how many times the flood part alternates with one without")
    p.add_argument("--flood-episode-s", type=float, default=1.0, help="an episode opens this often")
    p.add_argument("--recorder-niced-only", action="store_true",
                   help="recording.idle_priority false: the recorder process at nice 10 without SCHED_IDLE")
    p.add_argument("--image-publisher", nargs="+", metavar="TOPIC", help=argparse.SUPPRESS)  # the flood's cameras
    args = p.parse_args(argv)
    if args.image_publisher:
        return publish_images(args.image_publisher, args.flood_width, args.flood_height, args.flood_rate)
    mode = args.perception
    if args.recording_flood:
        mode = "topic"   # no detector beside the gate: the flood is the only load that differs
    if mode == "auto":
        mode = "inprocess" if os.environ.get("DEEPSPATIAL_MODEL") else "topic"
    if mode == "inprocess" and not os.environ.get("DEEPSPATIAL_MODEL"):
        p.error("--perception inprocess needs DEEPSPATIAL_MODEL (the detector model)")

    tmp = Path(tempfile.mkdtemp(prefix="gate_latency_"))
    cfg = tmp / "config.yaml"
    overrides: dict = {"events": {"path": str(tmp / "events.sqlite")}, "api": {"enabled": False}}
    if args.detector_threads:
        overrides["detector"] = {"intra_op_threads": args.detector_threads}
    if args.recording_flood:
        overrides.update(_flood_config(args.flood_cameras, not args.recorder_niced_only))
    cfg.write_text(yaml.safe_dump(overrides))
    domain = new_domain_id()
    env = ros_env(domain)
    procs = {"relay": RosProcess(["-m", "testbed.ros_standins", "relay", "--cmd-in", "bench/relay_in",
                                  "--cmd-out", "bench/relay_out"], env, "relay")}
    run_args = ["-m", "deepspatial.cli", "run", "--no-api", "--config", str(cfg)]
    if mode == "topic":
        run_args += ["--only", "supervisor"]
    procs["supervisor"] = RosProcess(run_args, {**env, "DEEPSPATIAL_EXECUTOR": args.executor}, "supervisor")
    if mode == "inprocess":
        duration = args.seconds + args.warmup + 90
        procs["camera"] = RosProcess(["-m", "testbed.ros_camera_publisher", "--loop", "--duration", str(duration),
                                      "--person-speed", "0.3", "--start-range", "6.0", "--end-range", "4.0",
                                      "--wait-subscribers", "60"], env, "camera")
    if args.recording_flood:
        topics = [c["color_topic"] for c in overrides["cameras"].values()]
        procs["cameras"] = RosProcess(["-m", "benchmarks.gate_latency", "--image-publisher", *topics,
                                       "--flood-width", str(args.flood_width), "--flood-height",
                                       str(args.flood_height), "--flood-rate", str(args.flood_rate)], env, "cameras")
    cameras = tuple(overrides["cameras"]) if "cameras" in overrides else ("front",)
    bench = Bench(domain, feed_tracks=(mode == "topic"), flood_episode_s=args.flood_episode_s, cameras=cameras)
    result: dict = {"mode": mode, "rate_hz": args.rate, "seconds": args.seconds,
                    "detector_threads": args.detector_threads, "executor": args.executor}
    try:
        wait_until(lambda: bench.state == "clear", 90.0, interval_s=0.05,
                   what="the supervisor to be clear: " + procs["supervisor"].output(20))
        if args.recording_flood:
            wait_until(lambda: bench.recording.get("recording_process_running") == "True", 60.0, interval_s=0.1,
                       what="the recorder process: " + procs["supervisor"].output(20))
            result.update(_flood_run(bench, args, procs, after_s=5.0))
            result.update({"cpus": os.cpu_count(), "machine": platform.processor() or platform.machine()})
            return _print(result)
        measured = _measure(bench, args.rate, args.warmup, args.seconds)
        sup, rel = measured["supervisor"], measured["relay"]
        hz = [h for h in bench.perception_hz if h > 0]
        result.update({
            **measured,
            "median_added_ms": None if sup["n"] == 0 else round(sup["median_ms"] - rel["median_ms"], 3),
            "perception_rate_hz": round(float(np.median(hz)), 2) if hz else None,
            "cpus": os.cpu_count(), "machine": platform.processor() or platform.machine(),
        })
        if sup["n"]:
            result["targets_met"] = {"median_within_0.5ms": sup["median_ms"] - rel["median_ms"] <= 0.5,
                                     "p99_le_5ms": sup["p99_ms"] <= 5.0}
    finally:
        bench.close()
        for proc in procs.values():
            proc.stop()
    return _print(result)


def _print(result: dict) -> int:
    def public(v):   # the raw latencies stay out of the printout
        return {k: public(x) for k, x in v.items() if not k.startswith("_")} if isinstance(v, dict) else v
    print(json.dumps(public(result), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

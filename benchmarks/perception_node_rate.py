"""The lexical front end on 640x480 RGB-D frames: every stage's latency, the process's CPU share, the node's rate.

1. In-process: ``FrameProcessor`` (real detector from DEEPSPATIAL_MODEL, lexical, Kalman tracker,
   the configured predictor) on rendered frames of the astronaut walking at the camera (``sim.sensors.camera``):
   letterbox, inference, postprocess (decode + NMS), lexical (depth crops), tracking, prediction and the
   whole frame -> tracks, median and p99, and the process CPU time per frame.
2. Cross-process, real DDS: ``testbed.ros_camera_publisher`` at ``--rate`` Hz -> ``deepspatial.perception_main``
   -> this process listening on the tracks topic: frames published vs tracks messages received, the
   node's drops by reason, every stage it times (its /diagnostics: message conversion, the processor's
   stages, publishing) and the perception process's CPU time over the stream (utime + stime from
   /proc/PID/stat, all its threads: DDS, executor, worker), as a share of one core, and each thread's share
   by its kernel name (``ds-perc-worker``, ``ds-perc-input``, Fast DDS's ``dds.*``, the main thread) with
   its minor page faults per frame sent.

``--cameras N``: N synthetic cameras (the publisher's ``--extra-camera``: the same frames, the same stamps, on
N topic sets) into the one node (a ``cameras:`` config of N entries); each stream is preceded by ``PREROLL_S``
of uncounted frames (a fresh publisher's start-up, see ``testbed.ros_camera_publisher --preroll``); printed
for each camera: the pairs the node took out of DDS (of the frames sent and pre-rolled: the node leaves its
images in the readers while its worker is busy, so the others were replaced there unread), its tracks
messages (% of sent: the frames processed, stamped in the counted stream), its frame -> tracks median /
p99 (detected frames, from the messages' own timings) and how many frames got no tracks message within the
first second of a stream and later (a start-up stall against a node that cannot keep up), then
``total perception CPU N% of one core``, and the in-process pipeline's CPU a frame (part 1, at the same rate and detector cap as the node) beside
the node's CPU a frame (over every tracks message) and their ratio: what DDS, the receiving and the copies
around the pipeline add. The host's speed drifts, so the node's stream is sent in ``--segments`` parts (3) and
the in-process pipeline is measured again in each pause and after the last, while the node idles; the ratio
is against the mean of every in-process figure, the node's CPU counted over its streams only. This process
keeps freed memory as the node's does (``supervisor.process_tuning.keep_freed_memory``).

The machine is shared: the load average is printed before and after. Targets (issue 16, 30 Hz camera):
at least 99 % of frames processed, frame -> tracks median <= 15 ms and p99 <= 30 ms, the perception
process at most 60 % of one core. The node runs with the configured detector (``--input-size``,
``--input-aspect``, ``--node-threads``, ``--max-detect-hz`` override it); frames beyond ``detector.max_rate_hz`` are coasted
(no detector), counted apart, and the frame -> tracks figures are those of the detected frames.
Run: DEEPSPATIAL_MODEL=... .venv/bin/python -m benchmarks.perception_node_rate [--rate 30] [--duration 20]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: Each stream starts with 1 s of the first frame that is not counted (``ros_camera_publisher --preroll``): a
#: fresh publisher's first sample can take a third of a second to leave, which would cost the node ten frames.
PREROLL_S = 1.0
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds.xml"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _q(values) -> str:
    a = np.asarray(values, float)
    return f"median {np.median(a):6.2f} ms  p99 {np.percentile(a, 99):6.2f} ms  (n={a.size})"


def _load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def _stat(stat_dir: Path) -> tuple[float, int]:
    """User + system CPU seconds and minor page faults from ``stat_dir``/stat (a process's /proc/PID or one
    thread's /proc/PID/task/TID)."""
    fields = (stat_dir / "stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"), int(fields[7])


def proc_cpu_s(pid: int) -> float:
    """CPU seconds (user + system, all threads) the process has used so far, from /proc/PID/stat."""
    return _stat(Path(f"/proc/{pid}"))[0]


def thread_stats(pid: int) -> dict[str, tuple[float, int]]:
    """CPU seconds and minor page faults so far of each of the process's threads, summed by the kernel's
    thread name."""
    out: dict[str, tuple[float, int]] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            cpu, faults = _stat(task)
            had = out.get(name, (0.0, 0))
            out[name] = (had[0] + cpu, had[1] + faults)
        except (OSError, ValueError):   # the thread ended meanwhile
            pass
    return out


def _frame_of(streams: list[tuple[float, int]], stamp_s: float, rate_hz: float) -> tuple[int, int] | None:
    """(stream, frame) of a stamp among the streams (first stamp, frames sent), or None: a pre-roll frame (stamped
    before its stream's first) or none of theirs."""
    for i, (t0, n) in enumerate(streams):
        k = round((stamp_s - t0) * rate_hz)
        if 0 <= k < n:
            return i, k
    return None


def _missed(streams: list[tuple[float, int]], stamps: list[float], rate_hz: float) -> tuple[int, int]:
    """Frames of the streams with no tracks message of their stamp: (within a stream's first second, later).
    A start-up stall shows in the first figure, a node that cannot keep up in both."""
    seen = {_frame_of(streams, s, rate_hz) for s in stamps}
    missing = [k for i, (_, n) in enumerate(streams) for k in range(n) if (i, k) not in seen]
    return sum(1 for k in missing if k < rate_hz), sum(1 for k in missing if k >= rate_hz)


def in_process(n_frames: int, threads: int, input_size: int, input_aspect: float, rate: float = 15.0,
               max_detect_hz: float = 0.0, quiet: bool = False) -> float:
    """Part 1; returns the mean process CPU ms a frame (coasted frames included, as the node's are); ``quiet``:
    print nothing."""
    from perception.types import OdomSample
    from testbed.ros_camera_publisher import Walk, render_frames
    from supervisor import config, perception_factory
    from deepspatial.model_store import open_detector

    cfg = config.merge(config.Config(), {"detector": {"intra_op_threads": threads, "input_size": input_size,
                                                       "input_aspect": input_aspect, "max_rate_hz": max_detect_hz}})
    detector = open_detector(cfg.detector)
    fp = perception_factory.build_frame_processor(cfg, detector)
    walk = Walk(person_speed_mps=1.0, start_range_m=6.0, end_range_m=2.5)
    frames = render_frames(walk, int(2 * walk.walk_s * rate), rate, 0.5, loop=True)
    stages = {k: [] for k in ("letterbox", "inference", "postprocess", "detector", "lexical", "tracking",
                              "prediction", "total")}
    cpu = []
    warmup = 10
    for k in range(n_frames + warmup):
        t = 1000.0 + k / rate
        fp.on_odom(OdomSample(t, 0.0, 0.0, 0.0))
        f = frames[k % len(frames)]
        c0 = time.process_time()
        frame = fp.process(f.color, f.depth_mm, f.intrinsics, t)
        if k >= warmup:
            cpu.append((time.process_time() - c0) * 1e3)
        if frame is None:
            raise SystemExit(f"frame dropped: {fp.last_drop}")
        if k >= warmup and frame.detected:
            for name in stages:
                stages[name].append(frame.timings_ms[name])
    if quiet:
        return float(np.mean(cpu))
    print(f"in-process, 640x480, {detector!r}, intra_op_threads={threads}, {rate:g} Hz stamps, detector capped "
          f"at {max_detect_hz:g} Hz (0 = none)")
    for name, values in stages.items():
        print(f"  {name:11s} {_q(values)}")
    print(f"  {'CPU time':11s} {_q(cpu)}  (process CPU per frame, all threads; mean {np.mean(cpu):.2f} ms)")
    return float(np.mean(cpu))


def cameras_yaml(n: int) -> str:
    """A ``cameras:`` section of ``n`` cameras on the publisher's topics (``front``, then ``cam1``...)."""
    if n == 1:
        return ""
    lines = ["cameras:"]
    for k in range(n):
        name, prefix = ("front", None) if k == 0 else (f"cam{k}", f"/cam{k}")
        topics = (("/camera/camera/color/image_raw", "/camera/camera/aligned_depth_to_color/image_raw",
                   "/camera/camera/color/camera_info") if prefix is None else
                  (f"{prefix}/color/image_raw", f"{prefix}/aligned_depth_to_color/image_raw",
                   f"{prefix}/color/camera_info"))
        lines += [f"  {name}:", "    translation_m: [0.0, 0.0, 0.5]",
                  *(f"    {key}: {topic}" for key, topic in zip(("color_topic", "depth_topic", "camera_info_topic"),
                                                                 topics))]
    return "\n".join(lines) + "\n"


def cross_process(duration_s: float, rate_hz: float, threads: int, input_size: int, input_aspect: float,
                  max_detect_hz: float, cameras: int = 1, segments: int = 1,
                  between: Callable[[], None] = lambda: None) -> float | None:
    """Part 2; returns the node's CPU ms a tracks message (None if it sent none). The stream is sent in
    ``segments`` runs of the publisher (``duration_s`` in all) into the one node, ``between()`` called in each
    pause (the node idles: its CPU is counted over the streams only)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    from supervisor.ros import ros_io

    domain = 1 + os.getpid() % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("perception_rate_listener", context=ctx)
    stamps: list[float] = []
    per_camera: dict[str, list[tuple[float, bool, float]]] = {}   # camera -> (view stamp, detected, total ms)
    diags: list[dict] = []

    def on_tracks(msg):
        d = json.loads(msg.data)
        stamps.append(d["stamp_s"])
        view = d.get("view") or {}
        per_camera.setdefault(view.get("camera", "?"), []).append(
            (view.get("stamp_s", d["stamp_s"]), d.get("detected", True), d["timings_ms"].get("total", 0.0)))

    subs = [node.create_subscription(String, "/deepspatial/tracks", on_tracks, ros_io.DATA_QOS)]

    def on_diag(msg):
        for st in msg.status:
            if st.name == "/deepspatial_perception":
                diags.append({kv.key: kv.value for kv in st.values})

    subs.append(node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, ros_io.DATA_QOS))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "cfg.yaml"
        cfg.write_text("ros:\n  diagnostics_period_s: 0.5\n"
                       f"detector:\n  intra_op_threads: {threads}\n  input_size: {input_size}\n"
                       f"  input_aspect: {input_aspect}\n"
                       f"  max_rate_hz: {max_detect_hz}\n" + cameras_yaml(cameras))
        env["ROS_LOG_DIR"] = str(Path(tmp) / "log")
        perc = subprocess.Popen([sys.executable, "-m", "deepspatial.perception_main", "--config", str(cfg)],
                                cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 60.0   # start the camera once we hear the node: no tracks missed
        while not all(sub.get_publisher_count() for sub in subs):
            if time.monotonic() > deadline or perc.poll() is not None:
                raise SystemExit("the perception node never published")
            time.sleep(0.05)
        runs = []   # each publisher run: its events, and the node's CPU and threads at each of them
        for k in range(segments):
            if k:
                between()
            pub = subprocess.Popen([sys.executable, "-m", "testbed.ros_camera_publisher", "--loop", "--duration",
                                    str(duration_s / segments), "--rate", str(rate_hz), "--preroll", str(PREROLL_S),
                                    "--start-range", "6.0",
                                    "--end-range", "2.5", "--linger", "1.0",
                                    *(a for c in range(1, cameras) for a in ("--extra-camera", f"/cam{c}"))],
                                   cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            events, cpu_at, threads_at = {}, {}, {}
            for line in pub.stdout:
                if line.startswith("{"):
                    ev = json.loads(line)
                    events[ev["event"]] = ev
                    cpu_at[ev["event"]] = (time.monotonic(), proc_cpu_s(perc.pid))
                    threads_at[ev["event"]] = thread_stats(perc.pid)
            pub.wait(30)
            runs.append((events, cpu_at, threads_at))
            if "done" not in events:
                break
        time.sleep(1.5)  # let the last tracks and one more diagnostics report arrive (benchmark, not a test)
        perc.terminate()
        out, _ = perc.communicate(timeout=20)
    ex.shutdown()
    spin.join(5.0)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    for events, _, _ in runs:
        if "done" not in events or "start" not in events:
            raise SystemExit("publisher did not finish: " + json.dumps(events) + "\nnode output:\n" + out[-3000:])
    windows = [(ev["start"]["t0"], ev["done"]["t_end"]) for ev, _, _ in runs]
    streams = [(ev["start"]["t0"], ev["done"]["frames"]) for ev, _, _ in runs]

    def counted(stamp: float) -> bool:   # a frame of a stream, not of its pre-roll or of another run
        return _frame_of(streams, stamp, rate_hz) is not None
    sent = sum(ev["done"]["frames"] for ev, _, _ in runs)
    prerolled = sum(ev.get("preroll", {}).get("frames", 0) for ev, _, _ in runs)
    streamed_s = sum(b - a for a, b in windows)
    got = sorted(s for s in stamps if counted(s))
    last = diags[-1] if diags else {}
    drops = {k[len("dropped."):]: int(v) for k, v in last.items() if k.startswith("dropped.")}
    print(f"cross-process at {rate_hz:g} Hz for {streamed_s:.1f} s in {segments} stream(s) "
          f"(Fast DDS, {Path(os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']).name})")
    print(f"  frames published {sent}, tracks messages received {len(got)} ({len(got) / max(sent, 1):.1%}), "
          f"sustained {len(got) / streamed_s:.2f} Hz over the streams")
    print(f"  node: pairs received {last.get('pairs_received', '?')}, frames processed "
          f"{last.get('frames_processed', '?')} ({last.get('frames_coasted', '?')} coasted: detector capped at "
          f"{max_detect_hz:g} Hz, 0 = none), drops by reason: {drops or 'none'}")
    for key in ("detector_ms", "frame_to_tracks_ms", "receive_to_publish_ms"):
        print(f"  node {key:22s} median {last.get(key + '_median', '?')} ms  p99 {last.get(key + '_p99', '?')} ms "
              "(last 300 frames)")
    stages = sorted(k[len("stage."):-len("_ms_median")] for k in last if k.startswith("stage.") and
                    k.endswith("_ms_median"))
    for name in stages:
        print(f"    stage {name:24s} median {last[f'stage.{name}_ms_median']:>6s} ms  "
              f"p99 {last[f'stage.{name}_ms_p99']:>6s} ms")
    for name, rows in sorted(per_camera.items()):
        rows = [r for r in rows if counted(r[0])]
        detected = [ms for _, det, ms in rows if det]
        received = last.get(f"camera.{name}.frames_received", last.get("pairs_received", "?"))
        print(f"  camera {name}: pairs taken {received} of {sent} sent and {prerolled} pre-rolled, tracks messages "
              f"{len(rows)} "
              f"({len(rows) / max(sent, 1):.1%} of sent), frame -> tracks "
              f"{_q(detected) if detected else 'none detected'}")
        early, late = _missed(streams, [r[0] for r in rows], rate_hz)
        print(f"    frames without a tracks message: {early} in the first second of a stream, {late} later")
    # the node's CPU over the streams only (start -> done of each run), not while it idled between them
    cpu_s = sum(cpu["done"][1] - cpu["start"][1] for _, cpu, _ in runs)
    wall_s = sum(cpu["done"][0] - cpu["start"][0] for _, cpu, _ in runs)
    per_thread: dict[str, list[float]] = {}
    for _, _, th in runs:
        for name, (c, f) in th["done"].items():
            c_0, f_0 = th["start"].get(name, (0.0, 0))
            acc = per_thread.setdefault(name, [0.0, 0.0])
            acc[0] += c - c_0
            acc[1] += f - f_0
    share = cpu_s / wall_s
    print(f"  perception process CPU {cpu_s:.2f} s over {wall_s:.2f} s of camera stream: "
          f"{share:.1%} of one core ({cpu_s / max(sent * cameras, 1) * 1e3:.1f} ms per frame sent)")
    by_thread = sorted((c / wall_s, f / max(sent * cameras, 1), k) for k, (c, f) in per_thread.items())
    print("  by thread (% of one core, minor page faults per frame sent): " + ", ".join(
        f"{k} {v:.1%} {f:.0f}" for v, f, k in reversed(by_thread) if v >= 0.005))
    print(f"total perception CPU {share * 100:.0f}% of one core ({cameras} camera{'s' if cameras > 1 else ''} "
          f"at {rate_hz:g} Hz)")
    return cpu_s / len(got) * 1e3 if got else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=300, help="in-process frames")
    ap.add_argument("--duration", type=float, default=20.0, help="cross-process seconds")
    ap.add_argument("--rate", type=float, default=15.0)
    ap.add_argument("--threads", default=None, help="detector intra-op thread counts to try in-process "
                                                    "(default: the configured one, then 1)")
    ap.add_argument("--node-threads", type=int, default=None, help="the node's detector threads (default: config)")
    ap.add_argument("--input-size", type=int, default=None, help="detector input size (default: config)")
    ap.add_argument("--input-aspect", type=float, default=None, help="detector input height / width, 1 = square "
                    "(default: config)")
    ap.add_argument("--max-detect-hz", type=float, default=None,
                    help="the node's detector.max_rate_hz, 0: detect every frame (default: config)")
    ap.add_argument("--cameras", type=int, default=1, help="synthetic cameras into the one node")
    ap.add_argument("--segments", type=int, default=3, help="the node's stream in this many parts, the in-process "
                    "pipeline measured again between them")
    ap.add_argument("--skip-ros", action="store_true")
    ap.add_argument("--skip-in-process", action="store_true")
    args = ap.parse_args()
    if not os.environ.get("DEEPSPATIAL_MODEL"):
        raise SystemExit("set DEEPSPATIAL_MODEL to the detector model (make sets it from ../shared/models)")
    from supervisor.config import Config

    default = Config().detector
    size = args.input_size or default.input_size
    aspect = default.input_aspect if args.input_aspect is None else args.input_aspect
    node_threads = args.node_threads or default.intra_op_threads
    tried = [int(t) for t in args.threads.split(",")] if args.threads else sorted({default.intra_op_threads, 1},
                                                                                  reverse=True)
    if args.cameras < 1 or args.segments < 1:
        raise SystemExit("--cameras and --segments must be >= 1")
    max_detect_hz = default.max_rate_hz if args.max_detect_hz is None else args.max_detect_hz
    from supervisor.process_tuning import keep_freed_memory

    # the node's process tuning here too, so the in-process pipeline is measured as the node runs it
    print(f"{os.cpu_count()} CPUs, {_load()}, freed memory kept for reuse: {keep_freed_memory()}")
    cpu_ms = {}
    for threads in ([] if args.skip_in_process else tried):
        cpu_ms[threads] = in_process(args.frames, threads, size, aspect, args.rate, max_detect_hz)
        print(_load())
    if not args.skip_ros:
        # the host's speed drifts (CPU steal): the node's stream comes in --segments parts with the in-process
        # pipeline run again between them and after, and the ratio is against the mean of every in-process run
        pipeline = [cpu_ms[node_threads]] if node_threads in cpu_ms else []

        def again() -> None:
            if pipeline:
                pipeline.append(in_process(args.frames, node_threads, size, aspect, args.rate, max_detect_hz,
                                           quiet=True))

        node_ms = cross_process(args.duration, args.rate, node_threads, size, aspect, max_detect_hz, args.cameras,
                                segments=args.segments, between=again)
        print(_load())
        if node_ms is not None and pipeline:
            again()
            mean = float(np.mean(pipeline))
            print(f"CPU a frame: in-process pipeline {', '.join(f'{v:.2f}' for v in pipeline)} ms (before, between "
                  f"and after the node's streams; mean {mean:.2f}), node {node_ms:.2f} ms, ratio {node_ms / mean:.2f}x")


if __name__ == "__main__":
    main()

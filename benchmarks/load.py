"""The supervisor under load over a real DDS graph (issue 7): 50 tracked objects at 15 Hz, commands at 20 Hz
and 200 API requests/s, every part in its own process.

Children: ``deepspatial run --only supervisor`` (API on a free port, SQLite log in a temporary directory),
the navigation and base stand-ins (``testbed.ros_standins``: every command carries its sequence number, so each
output is traced to the input it answers), a tracks publisher (``tracks`` below: the real tracker and
predictor run once at start on ``--objects`` people walking across the view 4-10 m ahead of a parked
robot, then the frames are replayed at 15 Hz with fresh stamps, so the publisher costs little CPU beside
the supervisor; odometry at 50 Hz) and an HTTP client (``api`` below: open-loop at ``--api-rate`` over
/status, /tracks, /events, /events/summary, /health and /metrics). Nothing comes at the robot, so the
state stays clear and every command must come back with its own sequence number.

Two phases: ``--idle`` s with empty frames and no API traffic (the baseline), then ``--duration`` s of
full load. Figures: missed commands (inputs with no traced answer, no zero and no newer command answered
within 0.5 s, the last second excluded; the command topics keep the last 5, so a process stalled for five
periods loses the oldest and the base gets the newer ones: counted as superseded), the
command's latency nav -> supervisor -> base (p50/p99/max, idle vs load), the supervisor's RSS (VmRSS from
/proc every second: start, end, growth), its CPU (% of one core, from /proc/PID/stat), the same two for
the API process (``api.isolation: process``), the API's replies and the event log's row counts.

    python -m benchmarks.load [--duration 60] [--idle 15] [--objects 50] [--api-rate 200] [--json out.json]
                              [--api-nice N] [--api-isolation process|thread]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sqlite3
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parent.parent
FASTDDS_PROFILE = ROOT / "config" / "fastdds.xml"

from benchmarks.http_client import nearest_rank, open_loop_gets

API_PATHS = ("/api/v1/status", "/api/v1/tracks", "/api/v1/events?limit=20", "/api/v1/events/summary",
             "/api/v1/health", "/api/v1/metrics")


# --- child: the tracks publisher ----------------------------------------------------------------------------

def _frames(objects: int, n: int, rate_hz: float) -> list[dict]:
    """``n`` encoded frames of ``objects`` people from the real pipeline (stamps rewritten on replay)."""
    import numpy as np

    from perception import codec
    from perception.types import Box, RobotState, Token
    from supervisor.config import Config
    from supervisor.perception_factory import build_pipeline

    pipeline = build_pipeline(Config())
    rng = np.random.default_rng(7)
    fwd = rng.uniform(4.0, 10.0, objects)
    lat0 = rng.uniform(-4.0, 4.0, objects)
    v = rng.uniform(0.3, 1.0, objects) * rng.choice([-1, 1], objects)
    out = []
    for k in range(n):
        t = k / rate_hz
        lat = (lat0 + v * t + 4.0) % 8.0 - 4.0   # across the view, wrapping round
        tokens = [Token("person", 0.9, Box(320.0, 240.0, 60.0, 160.0), t, position=(float(fwd[i]), float(lat[i]), 0.9),
                        hist_peak=100 + i % 50, valid_points=300) for i in range(objects)]
        frame = pipeline.step(tokens, t, RobotState(0.0, 0.0, 0.0, 0.0, 0.0, t))
        out.append(codec.encode_frame(frame))
    return out


def _restamp(d: dict, now: float) -> dict:
    d["stamp_s"] = now
    d["robot"]["stamp_s"] = now
    for tr in d["tracks"]:
        tr["last_stamp_s"] = now
    return d


def tracks_main(args) -> int:
    """Publish replayed frames at ``--rate`` (empty for ``--idle`` s, then ``--objects``) + odometry at 50 Hz."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String

    from supervisor.ros import ros_io

    t_build = time.perf_counter()
    loaded = _frames(args.objects, int(args.loop_s * args.rate), args.rate)
    empty = _frames(0, 1, args.rate)[0]
    print(json.dumps({"event": "built", "frames": len(loaded), "s": round(time.perf_counter() - t_build, 2),
                      "bytes": len(json.dumps(loaded[0]))}), flush=True)
    rclpy.init()
    node = rclpy.create_node("load_tracks")
    tracks = node.create_publisher(String, "/deepspatial/tracks", ros_io.DATA_QOS)
    odom = node.create_publisher(Odometry, "/odom", ros_io.DATA_QOS)
    t0 = time.time()
    switch_s = t0 + args.idle
    state = {"k": 0, "loaded": False}

    def on_tracks() -> None:
        now = time.time()
        if now >= switch_s and not state["loaded"]:
            state["loaded"] = True
            print(json.dumps({"event": "load", "t": now}), flush=True)
        if state["loaded"]:
            d = loaded[state["k"] % len(loaded)]
            state["k"] += 1
        else:
            d = empty
        tracks.publish(String(data=json.dumps(_restamp(d, now))))

    def on_odom() -> None:
        m = Odometry()
        ros_io.s_to_stamp(time.time(), m.header.stamp)
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        m.pose.pose.orientation.w = 1.0
        odom.publish(m)

    node.create_timer(1.0 / args.rate, on_tracks)
    node.create_timer(0.02, on_odom)
    print(json.dumps({"event": "ready", "t0": t0}), flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- child: the API client ----------------------------------------------------------------------------------

def api_main(args) -> int:
    """``--rate`` GETs per second for ``--duration`` s over ``--threads`` clients, open loop; one JSON line."""
    r = open_loop_gets(args.url, API_PATHS, args.rate, args.duration, args.threads)
    print(json.dumps({"event": "api", **r}), flush=True)
    return 0


# --- the orchestrator -----------------------------------------------------------------------------------------

def _json_lines(lines: list[str]):
    for line in list(lines):
        if line.startswith("{"):
            try:
                yield json.loads(line)
            except ValueError:
                pass


class ProcSampler:
    """VmRSS (kB) and CPU time of one process, sampled every ``period_s`` from /proc."""

    def __init__(self, pid: int, period_s: float = 1.0) -> None:
        self.pid, self.period_s = pid, period_s
        self.samples: list[tuple[float, int, float]] = []   # (wall s, rss kB, cpu s)
        self._stop = threading.Event()
        self._tick = os.sysconf("SC_CLK_TCK")
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def sample(self) -> Optional[tuple[float, int, float]]:
        try:
            status = Path(f"/proc/{self.pid}/status").read_text()
            stat = Path(f"/proc/{self.pid}/stat").read_text()
        except OSError:
            return None
        rss = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:"))
        fields = stat[stat.rindex(")") + 2:].split()
        cpu_s = (int(fields[11]) + int(fields[12])) / self._tick   # utime + stime
        return time.time(), rss, cpu_s

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            s = self.sample()
            if s is not None:
                self.samples.append(s)

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(2)

    def between(self, t0: float, t1: float) -> list[tuple[float, int, float]]:
        return [s for s in self.samples if t0 <= s[0] <= t1]


def _child_pid(parent: int, needle: str) -> Optional[int]:
    """The pid of ``parent``'s child whose command line contains ``needle`` (the API process), or None."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
            if int(text[text.rindex(")") + 2:].split()[1]) == parent and \
                    needle in (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                return int(stat.parent.name)
        except (OSError, ValueError):
            continue
    return None


def _usage(samples: list[tuple[float, int, float]], total_kb: int) -> dict:
    """RSS start / end (means of the first and last fifth), growth, and CPU as % of one core over ``samples``."""
    rss = [s[1] for s in samples]
    if not rss:
        return {"rss_kb": None, "rss_growth_kb": None, "mem_pct_end": math.nan, "cpu_pct": math.nan}
    n = max(1, len(rss) // 5)
    start, end = sum(rss[:n]) / n, sum(rss[-n:]) / n
    cpu_pct = math.nan
    if len(samples) > 1:   # process CPU seconds over wall seconds: % of one core
        cpu_pct = 100.0 * (samples[-1][2] - samples[0][2]) / (samples[-1][0] - samples[0][0])
    return {"rss_kb": {"start": int(start), "end": int(end), "min": min(rss), "max": max(rss), "samples": len(rss)},
            "rss_growth_kb": int(end - start), "mem_pct_end": 100.0 * end / total_kb if total_kb else math.nan,
            "cpu_pct": cpu_pct}


def _latency(nav_lines, base_lines, t0: float, t1: float, vx: float, seq_step: float) -> dict:
    """Commands published in [t0, t1): traced answers, answers by a zero (the gate in fault or stopped:
    a zero carries no sequence number, so one received within 0.5 s counts), misses, nav -> base latency."""
    pub = {d["pub"]: d["t"] for d in _json_lines(nav_lines) if "pub" in d and t0 <= d["t"] < t1}
    got: dict[int, float] = {}
    zeros: list[float] = []
    for d in _json_lines(base_lines):
        if "v" not in d:
            continue
        x = d["v"][0]
        if x == 0.0 or not math.isfinite(x):
            zeros.append(d["t"])
            continue
        s = round((x - vx) / seq_step)
        if s in pub and s not in got:
            got[s] = d["t"] - pub[s]
    lat = sorted(got.values())
    zeros.sort()
    untraced = sorted(set(pub) - set(got))
    by_zero = [s for s in untraced if _any_between(zeros, pub[s], pub[s] + 0.5)]
    # the command topics keep the last 5 (ros_io.COMMAND_QOS): a process stalled for 5 periods loses the oldest,
    # and the base gets the newer ones; superseded = a newer command answered within 0.5 s of this one's publish
    superseded = [s for s in untraced if s not in by_zero
                  and any(k > s and pub[s] <= pub[k] + d <= pub[s] + 0.5 for k, d in got.items())]
    missed = sorted(set(untraced) - set(by_zero) - set(superseded))
    return {"sent": len(pub), "answered": len(got), "answered_zero": len(by_zero),
            "superseded": len(superseded), "missed": len(missed),
            "missed_seqs": missed[:20], "p50_ms": nearest_rank(lat, 50) * 1e3, "p99_ms": nearest_rank(lat, 99) * 1e3,
            "max_ms": (lat[-1] * 1e3) if lat else math.nan}


def _any_between(sorted_xs: list[float], lo: float, hi: float) -> bool:
    import bisect

    i = bisect.bisect_left(sorted_xs, lo)
    return i < len(sorted_xs) and sorted_xs[i] <= hi


def _status(port: int) -> dict:
    """The supervisor's own counts (commands received, frames dropped) from GET /status."""
    import httpx

    try:
        st = httpx.get(f"http://127.0.0.1:{port}/api/v1/status", timeout=5.0).json()
    except (httpx.HTTPError, ValueError):
        return {}
    return {"commands": st["inputs"]["commands"]["count"], "dropped_frames": st["dropped_frames"]}


def _event_counts(db: Path) -> dict:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return dict(conn.execute("SELECT kind, COUNT(*) FROM events GROUP BY kind").fetchall())
    finally:
        conn.close()


def _meminfo_total_kb() -> int:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemTotal:"):
            return int(line.split()[1])
    return 0


def run_load(duration_s: float = 60.0, idle_s: float = 15.0, objects: int = 50, api_rate: float = 200.0,
             cmd_hz: float = 20.0, workdir: Optional[Path] = None, domain_id: Optional[int] = None,
             progress=None, api_settings: Optional[dict] = None) -> dict:
    """One run (see the module docstring); returns the figures as a dict. Children are always stopped."""
    from testbed.ros_standins import SEQ_STEP
    from testbed.ros_harness import RosProcess, free_port, new_domain_id, ros_env, wait_until

    import yaml

    say = progress or (lambda text: None)
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    work = Path(tmp.name if tmp else workdir)
    db = work / "events.sqlite"
    port = free_port()
    cfg = work / "config.yaml"
    api_cfg = {**(api_settings or {}), "enabled": True, "port": port}
    cfg.write_text(yaml.safe_dump({"events": {"path": str(db)}, "api": api_cfg}))
    env = ros_env(new_domain_id() if domain_id is None else domain_id)
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    vx = 0.3
    script = str(Path(__file__).resolve())
    procs: dict[str, RosProcess] = {}
    sampler = api_sampler = None
    try:
        procs["supervisor"] = RosProcess(["-m", "deepspatial.cli", "run", "--only", "supervisor", "--config", str(cfg)],
                                         env, "supervisor")
        procs["base"] = RosProcess(["-m", "testbed.ros_standins", "base"], env, "base")
        procs["nav"] = RosProcess(["-m", "testbed.ros_standins", "nav", "--rate", str(cmd_hz), "--vx", str(vx),
                                   "--wz", "0.1"], env, "nav")
        procs["tracks"] = RosProcess([script, "tracks", "--objects", str(objects), "--idle", str(idle_s + 5.0)],
                                     env, "tracks")
        sampler = ProcSampler(procs["supervisor"].proc.pid)
        procs["supervisor"].wait_for_line(lambda s: "ready" in s and "API" in s, 60.0)
        api_pid = _child_pid(procs["supervisor"].proc.pid, "api.child")   # None with api.isolation: thread
        api_sampler = ProcSampler(api_pid) if api_pid is not None else None
        procs["tracks"].wait_for_line(lambda s: '"ready"' in s, 120.0)
        # idle: the state clears once tracks and odometry are fresh; wait for traced answers, then measure
        wait_until(lambda: any("v" in d and d["v"][0] > vx / 2 for d in _json_lines(procs["base"].lines)),
                   30.0, interval_s=0.1, what="a command passed unchanged")
        t_idle = time.time()
        say(f"idle phase {idle_s:g} s")
        line = procs["tracks"].wait_for_line(lambda s: '"load"' in s, idle_s + 30.0)
        t_load = json.loads(line)["t"]
        t_idle_end = t_load
        procs["api"] = RosProcess([script, "api", "--url", f"http://127.0.0.1:{port}", "--rate", str(api_rate),
                                   "--duration", str(duration_s)], env, "api")
        say(f"load phase {duration_s:g} s: {objects} objects at 15 Hz, {cmd_hz:g} Hz commands, {api_rate:g} req/s")
        time.sleep(1.0)
        window = [(time.time(), _status(port).get("commands"))]   # the supervisor's own command count
        api_line = None
        while api_line is None:
            try:
                api_line = procs["api"].wait_for_line(lambda s: '"event": "api"' in s, 60.0)
            except TimeoutError:
                if time.time() > t_load + duration_s + 120.0 or procs["api"].proc.poll() is not None:
                    raise
                s = sampler.sample()
                if s is not None:
                    say(f"{s[0] - t_load:.0f} s: RSS {s[1] / 1024:.1f} MiB, CPU {s[2]:.0f} s")
        t_end = time.time()
        api = json.loads(api_line)
        served = _status(port)
        window.append((time.time(), served.get("commands")))
        served["nav_sent"] = max((d["pub"] for d in _json_lines(procs["nav"].lines) if "pub" in d), default=0)
        (ta, ca), (tb, cb) = window
        sent_ab = sum(1 for d in _json_lines(procs["nav"].lines) if "pub" in d and ta <= d["t"] < tb)
        got_ab = (cb - ca) if ca is not None and cb is not None else None
        served["window"] = {"nav_sent": sent_ab, "supervisor_received": got_ab}
        time.sleep(1.0)   # the last answers' lines reach the base's reader (bounded; excluded from misses)
        idle = _latency(procs["nav"].lines, procs["base"].lines, t_idle, t_idle_end, vx, SEQ_STEP)
        load = _latency(procs["nav"].lines, procs["base"].lines, t_load + 1.0, t_end - 1.0, vx, SEQ_STEP)
        samples = sampler.between(t_load, t_end)
        api_samples = api_sampler.between(t_load, t_end) if api_sampler is not None else None
        for smp in (sampler, api_sampler):
            if smp is not None:
                smp.stop()
        rc = procs["supervisor"].stop()
        stopped_zero = _last_output_zero(procs["base"])
        events = _event_counts(db)
    finally:
        for smp in (sampler, api_sampler):
            if smp is not None:
                smp.stop()
        for p in procs.values():
            p.stop()
        if tmp is not None:
            tmp.cleanup()
    total_kb = _meminfo_total_kb()
    usage = _usage(samples, total_kb)
    return {
        "duration_s": round(t_end - t_load, 1), "planned_s": duration_s, "idle_s": round(t_idle_end - t_idle, 1), "objects": objects,
        "api_rate": api_rate, "api_settings": api_settings or {}, "cmd_hz": cmd_hz, "idle": idle, "load": load,
        "p99_ratio": load["p99_ms"] / idle["p99_ms"] if idle["p99_ms"] > 0 else math.inf,
        **usage,
        "api_process": None if api_samples is None else _usage(api_samples, total_kb),
        "api": api, "supervisor_commands": served.get("commands"),
        "nav_sent": served["nav_sent"], "window_counts": served["window"],
        "dropped_frames": served.get("dropped_frames"), "events": events, "supervisor_rc": rc,
        "stopped_with_zero": stopped_zero,
        "cores": os.cpu_count(),
    }


def _last_output_zero(base) -> bool:
    outs = [d for d in _json_lines(base.lines) if "v" in d]
    return bool(outs) and outs[-1]["v"] == [0.0] * 6


def _print(r: dict) -> None:
    i, lo, rss = r["idle"], r["load"], r["rss_kb"]
    print(f"{r['cores']} cores; idle {r['idle_s']} s, load {r['duration_s']} s: {r['objects']} objects at 15 Hz, "
          f"{r['cmd_hz']:g} Hz commands, {r['api_rate']:g} API req/s")
    for name, p in (("idle", i), ("load", lo)):
        print(f"gate {name}: {p['answered']}/{p['sent']} answered, {p['answered_zero']} answered zero (fault), "
              f"{p['superseded']} superseded (a newer one answered within 0.5 s), {p['missed']} missed, "
              f"p50 {p['p50_ms']:.2f} ms p99 {p['p99_ms']:.2f} ms max {p['max_ms']:.2f} ms (nav -> supervisor -> base)")
    print(f"p99 load/idle = {r['p99_ratio']:.2f}x (target <= 2x)")
    a = r["api"]
    print(f"API: {a['requests']} requests in {a['elapsed_s']:.1f} s = {a['requests'] / a['elapsed_s']:.0f} req/s, "
          f"codes {a['codes']}, p50 {a['p50_ms']:.1f} ms p99 {a['p99_ms']:.1f} ms, late {a['late']}")
    print(f"supervisor RSS: start {rss['start'] / 1024:.1f} MiB, end {rss['end'] / 1024:.1f} MiB, "
          f"growth {r['rss_growth_kb'] / 1024:.1f} MiB ({r['mem_pct_end']:.2f} % of RAM); "
          f"CPU {r['cpu_pct']:.1f} % of one core")
    ap = r.get("api_process")
    if ap and ap["rss_kb"]:
        print(f"API process RSS: start {ap['rss_kb']['start'] / 1024:.1f} MiB, end {ap['rss_kb']['end'] / 1024:.1f} MiB, "
              f"growth {ap['rss_growth_kb'] / 1024:.1f} MiB; CPU {ap['cpu_pct']:.1f} % of one core")
    print(f"nav sent {r['nav_sent']}, supervisor: {r['supervisor_commands']} commands received, "
          f"{r['dropped_frames']} frames dropped "
          f"(during the load: nav sent {r['window_counts']['nav_sent']}, supervisor received "
          f"{r['window_counts']['supervisor_received']}); missed seqs idle {r['idle']['missed_seqs']} "
          f"load {r['load']['missed_seqs']}")
    print(f"events: {r['events']}; supervisor exit {r['supervisor_rc']}, last output zero: {r['stopped_with_zero']}")


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd")
    t = sub.add_parser("tracks", help="(child) the tracks + odometry publisher")
    t.add_argument("--objects", type=int, default=50)
    t.add_argument("--rate", type=float, default=15.0)
    t.add_argument("--idle", type=float, default=15.0, help="s of empty frames first")
    t.add_argument("--loop-s", type=float, default=8.0, help="s of frames computed, then replayed")
    a = sub.add_parser("api", help="(child) the HTTP client")
    a.add_argument("--url", required=True)
    a.add_argument("--rate", type=float, default=200.0)
    a.add_argument("--duration", type=float, default=60.0)
    a.add_argument("--threads", type=int, default=8)
    p.add_argument("--duration", type=float, default=60.0, help="s of full load")
    p.add_argument("--idle", type=float, default=15.0, help="s of baseline first")
    p.add_argument("--objects", type=int, default=50)
    p.add_argument("--api-rate", type=float, default=200.0)
    p.add_argument("--api-nice", type=int, help="the API process's nice value (config api.nice)")
    p.add_argument("--api-isolation", choices=("process", "thread"), help="config api.isolation")
    p.add_argument("--json", help="write the figures here too")
    args = p.parse_args(argv)
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    if args.cmd == "tracks":
        return tracks_main(args)
    if args.cmd == "api":
        return api_main(args)
    api = {k: v for k, v in (("nice", args.api_nice), ("isolation", args.api_isolation)) if v is not None}
    r = run_load(args.duration, args.idle, args.objects, args.api_rate, progress=lambda s: print(s, flush=True),
                 api_settings=api)
    _print(r)
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

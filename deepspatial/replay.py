"""`deepspatial replay BAG`: what the supervisor would have done on a recorded bag, without a live graph.

Reads a rosbag2 folder (sqlite3 or mcap storage) or a bare MCAP file with rosbags' reader: the camera topics,
camera info and odometry of the config's ``ros`` section (remappable with ``--topic``), and the navigation
command if the bag has it (otherwise a constant forward command at ``--cmd-hz``). Messages go in log-time
order through the real front end (``FrameProcessor``: detector, lexical, egomotion, tracker, prediction) and
the real ``SupervisorService``, whose clock is the bag's time, so timeouts, holds and stamps are the bag's.
Writes the event log, the episode recordings and ``<db>.summary.json`` (Table II and the stops). Same bag,
same events. Paced (``rate``), it prints its progress on ``out`` once a second. A bag missing a needed
stream is refused with the topics it lacks (an episode recording, which has no depth or camera info, is named
as such). A message it cannot use (non-finite odometry, a malformed image or camera info, bytes that do not
deserialize) is skipped and counted per kind in the summary (``skipped``, with the first reason); a stream
none of whose images can be used (an encoding it cannot read) is one clear ``ReplayError`` (exit 2). At
most ``PAIR_WAIT`` images of each stream wait for their pair, and as many pairs for their odometry.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from rosbags.highlevel import AnyReader

from perception.types import Intrinsics, OdomSample
from supervisor.build import build_service
from supervisor.config import Config, merge
from supervisor.core import SupervisorService
from supervisor.gate import Command
from supervisor.perception_factory import build_frame_processor
from supervisor.recording.messages import TYPESTORE
from supervisor.ros import ros_io


#: Images of one stream waiting for their pair, and pairs waiting for their odometry: more than a second of
#: a 30 Hz camera; past it the oldest goes (an image, counted as ``unpaired``; a pair, decided without waiting).
PAIR_WAIT = 32


class ReplayError(RuntimeError):
    """The bag cannot be replayed (missing topics, unreadable encodings); the text says which and why."""


@dataclass(frozen=True)
class ReplayResult:
    db: Path
    messages: int
    frames: int
    dropped_frames: int
    commands: int
    constant_command: bool
    duration_s: float
    episodes: int
    stops: int
    summary_path: Path
    skipped: dict = field(default_factory=dict)  # kind -> messages it could not use (``unpaired``: images)


def _open(bag: Path) -> AnyReader:
    if not bag.exists():
        raise ReplayError(f"{bag}: no such bag")
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise ReplayError(f"{bag}: not a rosbag2 folder (no metadata.yaml); give the bag's folder or an .mcap file")
    try:
        reader = AnyReader([bag], default_typestore=TYPESTORE)
        reader.open()
    except Exception as err:  # rosbags' reader errors: not a bag, unknown storage
        raise ReplayError(f"{bag}: cannot read it as a rosbag2 or MCAP file: {err}") from None
    return reader


#: What the pipeline needs from a bag: the ``--topic`` kind, the config's key, the message type it must have.
NEEDED = {"color": ("color", "sensor_msgs/msg/Image"), "depth": ("depth", "sensor_msgs/msg/Image"),
          "info": ("camera_info", "sensor_msgs/msg/CameraInfo"), "odom": ("odom", "nav_msgs/msg/Odometry")}
#: A topic only DeepSpatial's own episode recordings carry (supervisor.recording.recorder).
EPISODE_MARK = "/deepspatial/state"


def missing_topics_message(bag: Path, topics: dict[str, str], have: dict[str, str]) -> Optional[str]:
    """None when ``have`` (topic -> type) holds every needed stream, else one sentence: which are missing, a
    ``--topic`` remap only where a topic of the right type exists, and why an episode recording will not do."""
    norm = {t.lstrip("/") for t in have}
    missing = [k for k in NEEDED if topics[k].lstrip("/") not in norm]
    if not missing:
        return None
    parts = []
    for kind in missing:
        flag, msgtype = NEEDED[kind]
        others = sorted(t for t, ty in have.items() if ty == msgtype and t.lstrip("/") not in
                        {v.lstrip("/") for v in topics.values()})
        kind_name = msgtype.split("/")[-1]
        hint = f" (try --topic {flag}={others[0]})" if others else f" (no other {kind_name} topic to remap)"
        parts.append(f"{flag} {topics[kind]}{hint}")
    text = f"{bag}: the bag lacks what replay needs: {'; '.join(parts)}"
    if EPISODE_MARK in have or EPISODE_MARK.lstrip("/") in have:
        text += (". It is an episode recording DeepSpatial wrote (compressed frames, no depth or camera info): "
                 "those are for review (Foxglove, `deepspatial events plot`), not for replay; record the raw "
                 "camera, depth, camera_info and odom topics with `ros2 bag record`")
    return text


class Progress:
    """A paced replay's progress on ``out`` once a wall second: overwritten in place on a terminal, a line each
    otherwise (a log file gets no carriage returns)."""

    def __init__(self, out, total_s: float):
        self.out, self.total_s, self.last = out, total_s, None
        self.tty = bool(getattr(out, "isatty", lambda: False)())

    def update(self, bag_s: float, frames: int, force: bool = False) -> None:
        wall = time.monotonic()
        if self.out is None or (not force and self.last is not None and wall - self.last < 1.0):
            return
        self.last = wall
        text = f"replay: {bag_s:.1f} / {self.total_s:.1f} s of bag, {frames} frames"
        print(("\r" + text) if self.tty else text, end="" if self.tty else "\n", file=self.out, flush=True)

    def close(self) -> None:
        if self.out is not None and self.tty and self.last is not None:
            print(file=self.out, flush=True)


def _topics(cfg: Config) -> dict[str, str]:
    r = cfg.ros
    return {"color": r.color_topic, "depth": r.depth_topic, "info": r.camera_info_topic, "odom": r.odom_topic,
            "cmd": r.cmd_in_topic}


def _open_checked(bag: Path, topics: dict[str, str]) -> tuple[AnyReader, dict[str, str]]:
    """The open reader and its topics (-> type), or a ReplayError (reader closed) when a needed stream is missing."""
    reader = _open(bag)
    have = {c.topic: c.msgtype for c in reader.connections}
    problem = missing_topics_message(bag, topics, have)
    if problem:
        reader.close()
        raise ReplayError(problem)
    return reader, have


def check_bag(bag: str | Path, cfg: Config) -> None:
    """``bag`` opens and holds the streams ``cfg`` names, or a ReplayError saying what is wrong: checked before
    the detector loads, so a wrong path is answered as such and not with a model that is missing too."""
    _open_checked(Path(bag), _topics(cfg))[0].close()


def replay(bag: str | Path, cfg: Config, detector, db: str | Path, *, rate: Optional[float] = None,
           cmd_hz: float = 20.0, constant_cmd_mps: float = 0.3, sleep: Callable[[float], None] = time.sleep,
           out=None) -> ReplayResult:
    """Replay ``bag`` (see the module docstring). ``rate`` None = as fast as it goes, 1.0 = the bag's pace.

    Long because it is the one loop that feeds the bag's messages, in log-time order, to the front end and the
    supervisor: pacing, the constant command, pairing and the odometry wait read top to bottom in that order."""
    bag, db = Path(bag), Path(db)
    cfg = merge(cfg, {"events": {"path": str(db)}, "api": {"enabled": False}})
    topics = _topics(cfg)
    reader, have = _open_checked(bag, topics)
    try:
        norm = {t: t for t in have} | {t.lstrip("/"): t for t in have}
        duration_s = reader.duration * 1e-9  # the bag's own span (rosbag2 metadata, MCAP statistics)
        progress = Progress(out if rate is not None else None, duration_s)
        by_kind = {k: norm.get(t.lstrip("/")) for k, t in topics.items()}
        constant = by_kind["cmd"] is None
        now = [reader.start_time * 1e-9]  # the bag's clock from its first message on
        service = build_service(cfg, clock=lambda: now[0])
        processor = build_frame_processor(cfg, detector)
        service.start()
        stats = {"messages": 0, "frames": 0, "dropped": 0, "commands": 0}
        skipped: dict[str, int] = {}
        reasons: dict[str, str] = {}
        images_used = {"color": 0, "depth": 0}
        t_first, wall0 = None, time.monotonic()
        next_cmd = None
        intrinsics: Optional[Intrinsics] = None
        colour: dict[float, object] = {}
        depth: dict[float, object] = {}
        pending: list[tuple[float, object, object]] = []
        kind_of = {t: k for k, t in by_kind.items() if t is not None}
        conns = [c for c in reader.connections if c.topic in kind_of]
        try:
            for conn, t_ns, raw in reader.messages(connections=conns):
                t = t_ns * 1e-9
                if t_first is None:
                    t_first = t
                    next_cmd = t
                if rate is not None:
                    ahead = (t - t_first) / rate - (time.monotonic() - wall0)
                    if ahead > 0:
                        sleep(ahead)
                    progress.update(t - t_first, stats["frames"])
                if constant:  # the constant command, on the bag's time, up to this message
                    while next_cmd <= t:
                        now[0] = next_cmd
                        service.tick(next_cmd)
                        service.on_command(Command(linear_x=constant_cmd_mps), next_cmd)
                        stats["commands"] += 1
                        next_cmd += 1.0 / cmd_hz
                now[0] = t
                stats["messages"] += 1
                kind = kind_of[conn.topic]
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    if kind == "odom":
                        sample = OdomSample(*ros_io.odometry_to_tuple(msg))
                    elif kind == "info":
                        intrinsics = Intrinsics(*ros_io.camera_info_to_k(msg))
                    elif kind in ("color", "depth"):
                        image = ros_io.color_to_numpy(msg) if kind == "color" else ros_io.depth_to_numpy(msg)
                except Exception as err:  # noqa: BLE001 - rosbags' CDR errors, MessageError: skipped, counted
                    _skip(skipped, reasons, kind, f"{conn.topic} at {t:.3f} s: {type(err).__name__}: {err}")
                    continue
                if kind == "odom":
                    processor.on_odom(sample)
                    service.on_odom(sample)
                elif kind == "cmd":
                    tw = msg.twist if conn.msgtype.endswith("TwistStamped") else msg
                    service.tick(t)
                    service.on_command(Command.from_tuple(ros_io.twist_to_tuple(tw)), t)
                    stats["commands"] += 1
                elif kind in ("color", "depth"):
                    images_used[kind] += 1
                    waiting = colour if kind == "color" else depth
                    waiting[ros_io.stamp_to_s(msg.header.stamp)] = image
                    while len(waiting) > PAIR_WAIT:
                        waiting.pop(min(waiting))
                        skipped["unpaired"] = skipped.get("unpaired", 0) + 1
                    _pair(colour, depth, cfg.camera.sync_slop_s, pending)
                # a frame waits for the odometry at its stamp, as the live node waits (ros.odom_wait_s)
                span = processor.egomotion.span_s
                while pending and intrinsics is not None and (len(pending) > PAIR_WAIT or (
                        span is not None and pending[0][0] <= span[1] + 1e-9)):
                    stamp, rgb, dep = pending.pop(0)
                    _frame(processor, service, rgb, dep, intrinsics, stamp, stats)
                if len(pending) > PAIR_WAIT:  # no camera info yet: the oldest pairs go, as dropped frames
                    stats["dropped"] += len(pending) - PAIR_WAIT
                    del pending[:-PAIR_WAIT]
            for stamp, rgb, dep in pending:  # the last frames, after the last odometry
                if intrinsics is not None:
                    _frame(processor, service, rgb, dep, intrinsics, stamp, stats)
            status = service.status()
            progress.update(duration_s, stats["frames"], force=True)
        finally:
            progress.close()
            service.close()
    finally:
        reader.close()
    for kind, used in images_used.items():
        if not used and skipped.get(kind):
            raise ReplayError(f"{bag}: none of the {skipped[kind]} {kind} image(s) could be used: {reasons[kind]}")
    episodes = service.history.query(kind="collision", limit=10000)
    stops = [e for e in service.history.query(kind="transition", limit=10000) if e["state"] == "stopped"]
    summary = {"bag": str(bag), "events_db": str(db), "duration_s": duration_s,
               "constant_command": constant, "messages": stats["messages"], "frames": stats["frames"],
               "dropped_frames": stats["dropped"], "commands": stats["commands"],
               "table_ii": service.history.summary(), "episodes": len(episodes),
               "stops": [{"stamp_s": s["start_s"], "reason": s["reason"]} for s in stops],
               "recordings": status.recordings, "skipped": skipped, "skip_reasons": reasons}
    summary_path = db.with_name(db.name + ".summary.json")
    summary_path.write_text(json.dumps(summary, indent=1, default=str))
    return ReplayResult(db, stats["messages"], stats["frames"], stats["dropped"], stats["commands"], constant,
                        duration_s, len(episodes), len(stops), summary_path, skipped)


def _skip(skipped: dict, reasons: dict, kind: str, reason: str) -> None:
    """Count one message of ``kind`` that could not be used; the first reason per kind is kept for the summary."""
    skipped[kind] = skipped.get(kind, 0) + 1
    reasons.setdefault(kind, reason[:300])


def _pair(colour: dict, depth: dict, slop_s: float, pending: list) -> None:
    """Move colour/depth pairs whose stamps agree within ``slop_s`` to ``pending``, oldest first."""
    for cs in sorted(colour):
        match = min(depth, key=lambda ds: abs(ds - cs), default=None)
        if match is not None and abs(match - cs) <= slop_s:
            pending.append((cs, colour.pop(cs), depth.pop(match)))
            for old in [s for s in colour if s < cs]:
                colour.pop(old)
            for old in [s for s in depth if s < match]:
                depth.pop(old)
    pending.sort(key=lambda p: p[0])


def _frame(processor, service: SupervisorService, rgb, dep, intrinsics: Intrinsics, stamp: float, stats: dict) -> None:
    frame = processor.process(rgb, dep, intrinsics, stamp)
    service.on_image(stamp, rgb)
    if frame is None or frame.robot is None:
        stats["dropped"] += 1
        service.note_dropped_frames(1)
        return
    service.on_frame(frame.tracks, frame.forecasts, frame.robot, frame.stamp_s, frame.timings_ms)
    stats["frames"] += 1

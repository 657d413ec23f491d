"""`deepspatial run`: perception and supervision in one process, or one side of the Jetson + NUC split.

``only=None`` builds the perception node and the supervisor node in one process, each spun by its own
single-threaded executor (the supervisor's in the main thread), so the gate never waits behind perception's
callbacks, and the detector runs on the perception worker thread; frames go from that worker straight into
the supervisor (``FrameTap``), with no JSON and no DDS hop. ``DEEPSPATIAL_EXECUTOR=multi`` puts both nodes in
one MultiThreadedExecutor instead (callback groups keep the gate apart), slower here: see ``_executors``. ``only="perception"`` publishes
the tracks topic for a supervisor elsewhere; ``only="supervisor"`` consumes it. The REST API serves the
supervisor when ``api.enabled`` (``api`` overrides it). SIGINT and SIGTERM set a flag that ends the main loop; the
supervisor then publishes zero, the API stops and the event log is flushed and closed.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

from supervisor.config import FASTDDS_PROFILE
from supervisor.process_tuning import freeze_startup_heap, keep_freed_memory, shorten_gil_switch

SIDES = ("perception", "supervisor")


class _StopRequested:
    """SIGINT/SIGTERM -> a flag the main loop polls. Not an exception: raised inside an rclpy callback it
    would surface as another error, and rclpy's own handler shuts the context down under the executor."""

    def __init__(self) -> None:
        self.signum: Optional[int] = None
        self.event = threading.Event()

    def __call__(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        self.event.set()


def _executors(sup, perc, kind: str = "split") -> list:
    """The executors to spin, the first in the main thread. ``split``: one single-threaded executor per
    node, so the gate's path is one thread (wait, take, callback, publish) with no hand-off to a pool;
    ``multi``: both nodes in one MultiThreadedExecutor (4 threads) with the nodes' callback groups.
    Measured on a shared 2-core machine (benchmarks/gate_latency.py, perception at 15 Hz in-process, over a
    plain relay): ``multi`` added 4-5.6 ms to the median (p99 44-78 ms); ``split`` added 0.4-0.6 ms."""
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    nodes = [n for n in (sup, perc) if n is not None]
    if len(nodes) == 1 or kind == "split":
        out = []
        for n in nodes:
            ex = SingleThreadedExecutor()
            ex.add_node(n)
            out.append(ex)
        return out
    if kind != "multi":
        raise ValueError(f"DEEPSPATIAL_EXECUTOR must be split or multi, got {kind!r}")
    ex = MultiThreadedExecutor(num_threads=4)
    for n in nodes:
        ex.add_node(n)
    return [ex]


def _spin_quietly(executor) -> None:
    from rclpy.executors import ExternalShutdownException

    try:
        executor.spin()
    except ExternalShutdownException:
        pass


def ros_missing(quick: bool = False) -> Optional[str]:
    """None when rclpy imports; else the one line that says what to source or install. ``quick``: only look
    for the packages, without importing them (rclpy alone takes most of a second)."""
    if quick:
        import importlib.util

        if all(importlib.util.find_spec(name) is not None for name in ("rclpy", "lifecycle_msgs", "rosgraph_msgs")):
            return None
    try:
        import rclpy  # noqa: F401
        import lifecycle_msgs.msg  # noqa: F401
        import rosgraph_msgs.msg  # noqa: F401
    except ImportError as err:
        return (f"ROS 2 is not importable ({err}): source /opt/ros/jazzy/setup.bash first (in a venv made with "
                "--system-site-packages), or pip install 'deepspatial[ros]'")
    return None


class _StartFailed(Exception):
    """A start-up error already worded for the operator (``run`` prints it and returns 2)."""


@dataclass
class _Parts:
    """What ``run`` built, so that the teardown stops exactly that, in order."""

    processor: object = None
    service: object = None
    node_time: object = None
    sup: object = None
    perc: object = None
    server: object = None
    shipper: object = None
    nodes: list = field(default_factory=list)


#: how long a managed process stays up after its last node was shut down (see ``_finalizer``)
FINALIZED_LINGER_S = 1.0


def _finalizer(stop: "_StopRequested", nodes: int):
    """managed: the process ends once every node in it was shut down (the manager shuts them down one by one),
    a second later, so the GetState nav2_lifecycle_manager sends after each shutdown is still answered."""
    unfinalized = [nodes]
    lock = threading.Lock()

    def finalized() -> None:
        with lock:
            unfinalized[0] -= 1
            if unfinalized[0] <= 0:
                threading.Timer(FINALIZED_LINGER_S, stop.event.set).start()
    return finalized


def _build_processor(cfg):
    from perception.detector import DetectorError
    from deepspatial.model_store import open_detector
    from supervisor.perception_factory import build_frame_processor

    try:
        return build_frame_processor(cfg, open_detector(cfg.detector))
    except DetectorError as err:
        raise _StartFailed(f"detector: {err}") from None


def _start_service(cfg, node_name: str, ros_args: Optional[list[str]] = None):
    """The supervisor service on the supervisor node's clock (ROS time: /clock under use_sim_time), started."""
    from supervisor.build import build_service
    from supervisor.events.schema import EventLogError
    from supervisor.ros.ros_clock import NodeTime
    from supervisor.ros.ros_params import use_sim_time_given

    node_time = NodeTime(use_sim_time_given(node_name))
    try:
        # the recorder's frames, JPEG and MCAP in a child process of its own (supervisor/recording/process.py)
        service = build_service(cfg, clock=node_time, isolate_recorder=cfg.recording.isolation == "process",
                                ros_args=ros_args)
        service.start()
    except EventLogError as err:
        raise _StartFailed(f"event log: {err}") from None
    return service, node_time


def _build(parts: _Parts, cfg, only: Optional[str], managed: bool, stop: _StopRequested,
           ros_args: Optional[list[str]] = None):
    """Config overrides, then the perception pipeline, the service and the nodes ``only`` asks for; the
    returned config is the one everything was built from."""
    from supervisor.config import ConfigError
    from supervisor.live_config import LiveConfig
    from supervisor.ros.ros_params import ConfigParameters, config_with_overrides

    want_perception, want_supervisor = only != "supervisor", only != "perception"
    if want_supervisor:
        from supervisor.ros import supervisor_node
    if want_perception:
        from supervisor.ros import perception_node
    # parameters live on the supervisor node, or on the perception node when it runs alone
    holder_name = supervisor_node.NODE_NAME if want_supervisor else perception_node.NODE_NAME
    try:
        cfg = config_with_overrides(cfg, holder_name)  # before anything is built from it
    except ConfigError as err:
        raise _StartFailed(f"config: {err}") from None
    if want_perception:
        parts.processor = _build_processor(cfg)
    if want_supervisor:
        parts.service, parts.node_time = _start_service(cfg, supervisor_node.NODE_NAME, ros_args)
    holder = parts.service if parts.service is not None else LiveConfig(cfg)
    if parts.processor is not None:  # PATCH /config or a parameter set reaches the forecaster too
        from supervisor.perception_factory import follow_config

        follow_config(holder, parts.processor.pipeline)
    finalized = _finalizer(stop, int(want_perception) + int(want_supervisor))
    extra = {"on_finalized": finalized} if managed else {}
    if want_supervisor:
        node_class = supervisor_node.ManagedSupervisorNode if managed else supervisor_node.SupervisorNode
        parts.sup = node_class(cfg, parts.service, subscribe_tracks=not want_perception,
                               node_time=parts.node_time, **extra)
        parts.nodes.append(parts.sup)
        if parts.processor is not None:
            parts.processor = supervisor_node.FrameTap(parts.processor, parts.sup.on_frame, parts.service.on_image)
    if want_perception:
        perc_class = perception_node.ManagedPerceptionNode if managed else perception_node.PerceptionNode
        parts.perc = perc_class(cfg, parts.processor, **extra)
        parts.nodes.append(parts.perc)
    ConfigParameters(parts.nodes[0], holder)
    return cfg


def _start_api(parts: _Parts, cfg, api: Optional[bool]) -> None:
    if not (cfg.api.enabled if api is None else api) or parts.service is None:
        return
    from api.server import start_api

    try:
        parts.server = start_api(parts.service, cfg.api.model_copy(update={"enabled": True}))
    except RuntimeError as err:
        raise _StartFailed(f"api: {err}") from None
    if parts.sup is not None:
        parts.sup.api = parts.server


def _start_shipper(parts: _Parts, cfg) -> None:
    if cfg.fleet.enabled and parts.service is not None:  # its own process: never on the gate's path (fleet/process.py)
        from fleet.process import ShipperProcess

        parts.shipper = ShipperProcess(cfg).start()


def _spin(parts: _Parts, cfg, only: Optional[str], stop: _StopRequested) -> None:
    """Spin the nodes (perception's executor on a thread of its own) until a stop is requested."""
    from rclpy.executors import ExternalShutdownException

    executors = _executors(parts.sup, parts.perc, os.environ.get("DEEPSPATIAL_EXECUTOR", "split"))
    for side in executors[1:]:
        threading.Thread(target=_spin_quietly, args=(side,), name="perception-executor", daemon=True).start()
    sides = " + ".join(SIDES if only is None else (only,))
    api_text = f", API {parts.server.url}" if parts.server else ""
    parts.nodes[0].get_logger().info(f"deepspatial run: {sides} ready{api_text}; "
                                     f"{cfg.ros.cmd_in_topic} -> {cfg.ros.cmd_out_topic}")
    bring_up = _log_bring_up(parts, cfg, only)  # noqa: F841 - its timer lives as long as the loop
    freeze_startup_heap()  # after start-up, before the loop: see supervisor/process_tuning.py
    shorten_gil_switch()
    try:
        while not stop.event.is_set():
            executors[0].spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for ex in executors:
            ex.shutdown(timeout_sec=2.0)


def _config_lines(cfg, config_path) -> list[str]:
    """The bring-up's first lines: which file, and each setting that differs from the built-in default."""
    from supervisor.config import DEFAULT_CONFIG_PATH, flatten, validate

    defaults = flatten(validate({}).model_dump())
    changed = {k: v for k, v in flatten(cfg.model_dump()).items() if defaults.get(k) != v}
    lines = [f"config {config_path or DEFAULT_CONFIG_PATH}"
             + ("" if changed else " (every value the built-in default)")]
    lines += [f"  {k} = {v!r}" for k, v in sorted(changed.items())]
    return lines


def _waited_topics(cfg, only: Optional[str]) -> dict[str, list[str]]:
    """The input each side waits for -> its topics (the keys are SupervisorService's input names)."""
    r = cfg.ros
    camera = [r.color_topic, r.depth_topic, r.camera_info_topic] if only != "supervisor" else [r.tracks_topic]
    topics = {"camera": camera, "odom": [r.odom_topic]}
    if only != "perception":
        topics["commands"] = [r.cmd_in_topic]
    return topics


class _BringUpLog:
    """Logs like a Nav2 node's bring-up: each awaited input when it first arrives, and every state change
    (polled from the service's status on a node timer: the nodes' own callbacks stay as they are)."""

    def __init__(self, node, service, topics: dict[str, list[str]]) -> None:
        self.node, self.service, self.topics = node, service, topics
        self.seen: set[str] = set()
        self.state: Optional[str] = None
        self.started = node.get_clock().now()
        if service is not None:
            self.timer = node.create_timer(0.2, self.poll)

    def poll(self) -> None:
        st = self.service.status()
        log = self.node.get_logger()
        for name, topics in self.topics.items():
            got = st.inputs.get(name)
            if name not in self.seen and got is not None and got.count > 0:
                self.seen.add(name)
                left = [n for n in self.topics if n not in self.seen]
                log.info(f"{name} arrived ({', '.join(topics)})" + (f"; still waiting for {', '.join(left)}"
                                                                     if left else "; every input is in"))
        if st.state != self.state:
            reason = f" ({st.last_reason})" if st.last_reason else ""
            log.info(f"state {self.state or 'start'} -> {st.state}{reason}" if self.state else
                     f"state {st.state}{reason}")
            self.state = st.state


def log_intent(cfg, only: Optional[str] = None, api: Optional[bool] = None, config_path=None,
               log_level: str = "info", out=sys.stderr) -> None:
    """Before ROS, the model and the nodes are loaded (seconds on a busy machine): the config, what will be
    awaited, where the API will listen. Printed in the ROS console's format by hand, because importing rclpy
    alone takes most of a second here and the operator should see at once what the process waits for."""
    if log_level not in ("debug", "info"):
        return
    lines = _config_lines(cfg, config_path)
    lines.append("waiting for " + "; ".join(f"{name} on {', '.join(t)}"
                                            for name, t in _waited_topics(cfg, only).items()))
    if (cfg.api.enabled if api is None else api) and only != "perception":
        where = f"http://{cfg.api.host}:{cfg.api.port}/" if cfg.api.port else f"http://{cfg.api.host}:<a free port>/"
        lines.append(f"API and dashboard will listen on {where} (starting the detector and the nodes first)")
    for line in lines:
        print(f"[INFO] [{time.time():.9f}] [deepspatial_run]: {line}", file=out, flush=True)


def _log_bring_up(parts: _Parts, cfg, only: Optional[str]) -> "_BringUpLog":
    if parts.server is not None:
        parts.nodes[0].get_logger().info(f"API and dashboard at {parts.server.url}/ "
                                         f"(status {parts.server.url}/api/v1/status)")
    return _BringUpLog(parts.nodes[0], parts.service, _waited_topics(cfg, only))


def _teardown(parts: _Parts) -> None:
    """Zero out before anything else goes away, then perception, the API, the log, the nodes."""
    if parts.sup is not None:
        parts.sup.stop()
    if parts.perc is not None:
        parts.perc.close()
    if parts.server is not None:
        parts.server.stop()
    if parts.shipper is not None:
        parts.shipper.stop()
    if parts.service is not None:
        parts.service.close()
    for n in parts.nodes:
        n.destroy_node()


def run(cfg, only: Optional[str] = None, api: Optional[bool] = None, ros_args: Optional[list[str]] = None,
        out=sys.stderr, managed: bool = False, log_level: str = "info", config_path=None,
        announced: bool = False) -> int:
    """Run until SIGINT/SIGTERM (or, ``managed``, the lifecycle shutdown). Start-up errors (model, event log,
    API port) print one line, return 2. ``managed``: the supervisor is a lifecycle node (supervisor_node).
    ``announced``: the caller already printed ``log_intent``."""
    if only not in (None, *SIDES):
        raise ValueError(f"only must be one of {SIDES}, got {only!r}")
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))  # before rclpy.init
    keep_freed_memory()   # received images reuse memory instead of page-faulting: supervisor/process_tuning.py
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = _StopRequested()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=["deepspatial", "--ros-args", "--log-level", log_level, *(ros_args or [])],
               signal_handler_options=SignalHandlerOptions.NO)
    parts = _Parts()
    if not announced:
        log_intent(cfg, only, api, config_path, log_level)
    try:
        cfg = _build(parts, cfg, only, managed, stop, ros_args)
        _start_api(parts, cfg, api)
        _start_shipper(parts, cfg)
        _spin(parts, cfg, only, stop)
        return 0
    except _StartFailed as err:
        print(f"deepspatial run: {err}", file=out)
        return 2
    finally:
        try:
            _teardown(parts)
        finally:
            rclpy.try_shutdown()
            for s, h in old.items():
                signal.signal(s, h)
            if parts.sup is not None:
                print(f"deepspatial run: stopped in state {parts.service.state.value}; event log closed", file=out)

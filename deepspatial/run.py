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
from typing import Optional

from supervisor.config import FASTDDS_PROFILE
from supervisor.process_tuning import freeze_startup_heap, shorten_gil_switch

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


def ros_missing() -> Optional[str]:
    """None when rclpy imports; else the one line that says what to source or install."""
    try:
        import rclpy  # noqa: F401
        import lifecycle_msgs.msg  # noqa: F401
        import rosgraph_msgs.msg  # noqa: F401
    except ImportError as err:
        return (f"ROS 2 is not importable ({err}): source /opt/ros/jazzy/setup.bash first (in a venv made with "
                "--system-site-packages), or pip install 'deepspatial[ros]'")
    return None


#: how long a managed process stays up after its last node was shut down (see ``run``)
FINALIZED_LINGER_S = 1.0


def run(cfg, only: Optional[str] = None, api: Optional[bool] = None, ros_args: Optional[list[str]] = None,
        out=sys.stderr, managed: bool = False) -> int:
    """Run until SIGINT/SIGTERM (or, ``managed``, the lifecycle shutdown). Start-up errors (model, event log,
    API port) print one line, return 2. ``managed``: the supervisor is a lifecycle node (supervisor_node)."""
    if only not in (None, *SIDES):
        raise ValueError(f"only must be one of {SIDES}, got {only!r}")
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))  # before rclpy.init
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from supervisor.config import ConfigError
    from supervisor.core import SupervisorService
    from supervisor.events.schema import EventLogError
    from supervisor.live_config import LiveConfig
    from supervisor.ros.ros_clock import NodeTime
    from supervisor.ros.ros_params import ConfigParameters, config_with_overrides, use_sim_time_given

    want_perception, want_supervisor = only != "supervisor", only != "perception"
    stop = _StopRequested()
    # managed: the process ends once every node in it was shut down (the manager shuts them down one by one),
    # a second later, so the GetState nav2_lifecycle_manager sends after each shutdown is still answered
    unfinalized = [int(want_perception) + int(want_supervisor)]
    finalized_lock = threading.Lock()

    def finalized() -> None:
        with finalized_lock:
            unfinalized[0] -= 1
            if unfinalized[0] <= 0:
                threading.Timer(FINALIZED_LINGER_S, stop.event.set).start()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=["deepspatial", "--ros-args", *(ros_args or [])] if ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    processor = service = None
    nodes, sup, perc, server, shipper = [], None, None, None, None
    try:
        if want_supervisor:
            from supervisor.ros import supervisor_node
        if want_perception:
            from supervisor.ros import perception_node
        # parameters live on the supervisor node, or on the perception node when it runs alone
        holder_name = supervisor_node.NODE_NAME if want_supervisor else perception_node.NODE_NAME
        try:
            cfg = config_with_overrides(cfg, holder_name)  # before anything is built from it
        except ConfigError as err:
            print(f"deepspatial run: config: {err}", file=out)
            return 2
        if want_perception:
            from perception.detector import DetectorError
            from deepspatial.model_store import open_detector
            from supervisor.perception_factory import build_frame_processor

            try:
                processor = build_frame_processor(cfg, open_detector(cfg.detector))
            except DetectorError as err:
                print(f"deepspatial run: detector: {err}", file=out)
                return 2
        if want_supervisor:
            try:
                # the service's clock is the supervisor node's (ROS time: /clock under use_sim_time)
                node_time = NodeTime(use_sim_time_given(supervisor_node.NODE_NAME))
                built = SupervisorService(cfg, clock=node_time)
                built.start()
            except EventLogError as err:
                print(f"deepspatial run: event log: {err}", file=out)
                return 2
            service = built
        holder = service if service is not None else LiveConfig(cfg)
        if processor is not None:  # PATCH /config or a parameter set reaches the forecaster too
            from supervisor.perception_factory import follow_config

            follow_config(holder, processor.pipeline)
        if want_supervisor:
            if managed:
                sup = supervisor_node.ManagedSupervisorNode(cfg, service, subscribe_tracks=not want_perception,
                                                            node_time=node_time, on_finalized=finalized)
            else:
                sup = supervisor_node.SupervisorNode(cfg, service, subscribe_tracks=not want_perception,
                                                     node_time=node_time)
            nodes.append(sup)
            if processor is not None:
                processor = supervisor_node.FrameTap(processor, sup.on_frame, service.on_image)
        if want_perception:
            if managed:
                perc = perception_node.ManagedPerceptionNode(cfg, processor, on_finalized=finalized)
            else:
                perc = perception_node.PerceptionNode(cfg, processor)
            nodes.append(perc)
        ConfigParameters(nodes[0], holder)
        use_api = cfg.api.enabled if api is None else api
        if use_api and service is not None:
            from api.server import start_api

            try:
                server = start_api(service, cfg.api.model_copy(update={"enabled": True}))
            except RuntimeError as err:
                print(f"deepspatial run: api: {err}", file=out)
                return 2
            if sup is not None:
                sup.api = server
        if cfg.fleet.enabled and service is not None:  # its own process: never on the gate's path (fleet/process.py)
            from fleet.process import ShipperProcess

            shipper = ShipperProcess(cfg).start()
        executors = _executors(sup, perc, os.environ.get("DEEPSPATIAL_EXECUTOR", "split"))
        for side in executors[1:]:
            threading.Thread(target=_spin_quietly, args=(side,), name="perception-executor", daemon=True).start()
        sides = " + ".join(SIDES if only is None else (only,))
        api_text = f", API {server.url}" if server else ""
        nodes[0].get_logger().info(f"deepspatial run: {sides} ready{api_text}; "
                                   f"{cfg.ros.cmd_in_topic} -> {cfg.ros.cmd_out_topic}")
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
        return 0
    finally:
        try:
            if sup is not None:
                sup.stop()   # zero out before anything else goes away
            if perc is not None:
                perc.close()
            if server is not None:
                server.stop()
            if shipper is not None:
                shipper.stop()
            if service is not None:
                service.close()
            for n in nodes:
                n.destroy_node()
        finally:
            rclpy.try_shutdown()
            for s, h in old.items():
                signal.signal(s, h)
            if sup is not None:
                print(f"deepspatial run: stopped in state {service.state.value}; event log closed", file=out)

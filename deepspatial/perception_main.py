"""`python -m deepspatial.perception_main`: the perception node alone in its process (the Jetson side).

The same node as ``deepspatial run --only perception``; kept as a module of its own for launch files and the
cross-process tests. Config and model are loaded first (a clear error, exit 2, if either is bad); SIGINT and
SIGTERM set a flag the main thread waits on while the executor spins on a thread of its own (rclpy's own
handler would shut the context down under the executor).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import traceback
from typing import Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from deepspatial.model_store import open_detector
from supervisor.config import FASTDDS_PROFILE
from supervisor.process_tuning import freeze_startup_heap, keep_freed_memory, name_os_thread
from supervisor.ros.perception_node import NODE_NAME, PerceptionNode
from supervisor.ros.ros_params import ConfigParameters, config_with_overrides


def _parse(argv: Optional[list[str]]) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(prog="python -m deepspatial.perception_main", description=__doc__.split("\n")[0])
    parser.add_argument("--config", help="YAML config file (default: config/default.yaml)")
    return parser.parse_known_args(argv)


def _spin(executor, stopping: threading.Event, failed: list[str]) -> None:
    name_os_thread("ds-perc-ros")
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    except Exception:   # a bug in a service or timer callback: the process ends, saying why
        failed.append(traceback.format_exc())
    finally:
        stopping.set()


def main(argv: Optional[list[str]] = None) -> int:
    """Load config and model (clear error, exit 2, if either is bad), then spin until SIGINT/SIGTERM."""
    # before rclpy.init creates the DDS participant
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    keep_freed_memory()   # received images reuse memory instead of page-faulting: supervisor/process_tuning.py
    args, ros_args = _parse(sys.argv[1:] if argv is None else argv)
    from perception.detector import DetectorError
    from supervisor import config as config_mod
    from supervisor.live_config import LiveConfig
    from supervisor.perception_factory import build_frame_processor, follow_config

    rclpy.init(args=[sys.argv[0], *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    try:
        cfg = config_with_overrides(config_mod.load(args.config), NODE_NAME)
        detector = open_detector(cfg.detector)
    except (config_mod.ConfigError, DetectorError) as err:
        print(f"perception node: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    node = PerceptionNode(cfg, build_frame_processor(cfg, detector))
    live = LiveConfig(cfg)
    follow_config(live, node.processor.pipeline)
    ConfigParameters(node, live)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    cameras = "; ".join(f"camera {c.name}: colour {c.color_topic}, depth {c.depth_topic}" for c in cfg.camera_sources())
    node.get_logger().info(f"perception node ready: {detector!r}; {cameras}; odometry {cfg.ros.odom_topic} -> "
                           f"{cfg.ros.tracks_topic}")
    # Our handler, not rclpy's: it only sets a flag, so the context outlives the spin and cleanup runs on it.
    # (rclpy's handler shuts the context down under a spinning executor: "context is not valid", exit 1.)
    # The executor spins on a thread of its own without a timeout (a spin_once timeout makes a timer and
    # rebuilds the wait set ten times a second); this thread waits for the flag.
    stopping = threading.Event()
    failed: list[str] = []
    previous = {sig: signal.signal(sig, lambda *_: stopping.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    spinner = threading.Thread(target=_spin, args=(executor, stopping, failed), name="perception-ros", daemon=True)
    freeze_startup_heap()  # GC pauses would delay frames: see supervisor/process_tuning.py
    spinner.start()
    try:
        while not stopping.wait(1.0):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        node.close()
        # plain print, flushed: the last word on stdout, whatever state /rosout is in
        print(f"perception node stopped: {node.stats.frames_processed} frames processed, "
              f"drops {dict(node.stats.drops)}", flush=True)
        executor.shutdown()
        spinner.join(5.0)
        node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if failed:
        print(f"perception node: its executor stopped on an error:\n{failed[0]}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The shipper inside ``deepspatial run``: a process of its own (spawned, lower CPU priority), so a slow
network, a database that is down or a large upload never touches the gate's interpreter or its thread.

It only reads the event log file (SQLite WAL: readers never block the writer) and the recordings on disk;
nothing is sent to it from the control path. A database or store that does not answer, at start or later, is
a warning and a backoff, never the end: the robot keeps logging locally and the backlog ships when they return.
"""
from __future__ import annotations

import logging
import multiprocessing
import signal
import threading
from typing import Optional

from supervisor.process_tuning import lower_priority

log = logging.getLogger(__name__)


def _main(fleet: dict, events_path: str) -> None:
    from fleet.shipper import TRANSIENT, Shipper, ShipError, ShipUnreachable

    lower_priority(int(fleet.get("nice", 10)))
    logging.basicConfig(level=logging.INFO, format="deepspatial fleet shipper: %(message)s")
    stop = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: stop.set())
    try:
        shipper = Shipper(fleet["db"], events_path, fleet["recordings"], fleet["robot"],
                          batch_rows=fleet["batch_rows"], max_recording_mb=fleet["max_recording_mb"],
                          recording_wait_s=fleet["recording_wait_s"])
    except ShipError as err:
        log.error("%s; not shipping", err)
        return
    delay = 0.5
    while not stop.is_set():
        try:
            shipper.open()
            break
        except (ShipUnreachable, *TRANSIENT) as err:
            log.warning("%s; retrying in %.1f s", str(err).splitlines()[0], delay)
            shipper.close()
            stop.wait(delay)
            delay = min(delay * 2.0, fleet["max_backoff_s"])
        except ShipError as err:
            log.error("%s; not shipping", err)
            return
    if stop.is_set():
        return
    log.info("shipping %s as robot %s", events_path, fleet["robot"])
    try:
        shipper.run(follow=True, stop=stop, poll_s=fleet["poll_s"], max_backoff_s=fleet["max_backoff_s"])
    finally:
        shipper.close()


class ShipperProcess:
    """Start with the service, stop (SIGTERM, then kill) with it."""

    def __init__(self, cfg) -> None:
        self.fleet = cfg.fleet.model_dump()
        self.events_path = str(cfg.events.path)
        self.proc: Optional[multiprocessing.Process] = None

    def start(self) -> "ShipperProcess":
        ctx = multiprocessing.get_context("spawn")  # no copy of the supervisor's threads or ROS state
        self.proc = ctx.Process(target=_main, args=(self.fleet, self.events_path), name="deepspatial-shipper",
                                daemon=True)
        self.proc.start()
        return self

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        if self.proc is None:
            return
        self.proc.terminate()
        self.proc.join(timeout_s)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(2.0)
        self.proc = None

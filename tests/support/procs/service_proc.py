"""Child process for the shutdown test: the real SupervisorService under load until SIGTERM / SIGINT, then
``close()``, then one JSON line with what it recorded.

Usage: ``python tests/support/procs/service_proc.py DB``. Prints ``ready`` once the log is open; on the signal it
stops feeding, closes the service and prints ``{"rows": n, "dropped": d, ...}``: ``rows`` is how many rows
the log accepted (LogEvents and opened collision episodes), which the parent then counts in the file.
"""
import json
import signal
import sys
import threading
import time

from perception.types import Forecast, OdomSample, Prediction, RobotState, Track, TrackState
from supervisor.build import build_service
from supervisor.config import Config
from supervisor.events.writer import EventWriter
from supervisor.gate import Command
from supervisor.events.records import EpisodeOpen, LogEvent


class CountingLog(EventWriter):
    """The real log, counting the rows it accepted (what must be in the file after close)."""

    rows = 0

    def record(self, event):
        seq = super().record(event)
        if seq is not None and isinstance(event, (LogEvent, EpisodeOpen)):
            self.rows += 1
        return seq


def _person(t: float, colliding: bool):
    track = Track(1, "person", True, True, TrackState.CONFIRMED, (1.0 if colliding else 6.0, 0.0), (-1.0, 0.0),
                  (0.0, 0.0), (0.01, 0.0, 0.0, 0.01), 10, 0, 3.0, t)
    preds = tuple(Prediction(1, h, (1.0 - h, 0.0), 0.1, (0.0, 0.0), 0.2 if colliding else 5.0, colliding)
                  for h in (1.0, 3.0, 5.0))
    return track, Forecast(1, preds, 1.0, 0.2 if colliding else 5.0, colliding, 0.5)


def main(db: str) -> int:
    stop = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: stop.set())
    log = CountingLog(db)
    service = build_service(Config(), events=log)
    service.start()
    print("ready", flush=True)
    n = 0
    while not stop.is_set():
        now = time.time()
        robot = RobotState(0.0, 0.0, 0.0, 0.3, 0.0, now)
        service.on_odom(OdomSample(now, 0.0, 0.0, 0.0, 0.3, 0.0))
        track, fc = _person(now, colliding=(n // 20) % 2 == 1)   # alternate: transitions and episodes
        service.on_frame([track], [fc], robot, now)
        service.on_command(Command(0.3 if n % 7 else float("nan")), now)  # some non-finite: command events
        if n % 50 == 0:
            # rising: a smaller threshold weakens supervision, refused while running
            service.apply_config({"collision": {"alive_threshold_m": min(20.0, 0.7 + n / 100_000)}})
        n += 1
        stop.wait(0.002)
    service.close()
    h = log.health()
    print(json.dumps({"rows": log.rows, "dropped": h["dropped"], "written": h["written"], "cycles": n,
                      "writable_after_close": h["writable"]}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

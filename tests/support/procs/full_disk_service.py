"""Child process: a SupervisorService whose event log hits a file-size limit (RLIMIT_FSIZE: "the disk is
full" for this process alone, no mount needed), with the API served on a free port.

Usage: ``python tests/support/procs/full_disk_service.py DB``. Prints one JSON line (health, gating result, API
port), then serves until stdin closes.
"""
import json
import os
import resource
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from gating_check import SimClock, clear_service, feed, gating_still_works  # noqa: E402

from api.server import start_api  # noqa: E402
from supervisor.config import ApiSettings  # noqa: E402
from supervisor.events.records import LogEvent  # noqa: E402


def main(db: str) -> int:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # past the limit write() fails with EFBIG instead of a kill
    clock = SimClock()
    svc = clear_service(db, clock)
    feed(svc, clock, 5)
    assert svc.events.flush(5.0) and svc.events.health()["writable"]
    largest = max(os.path.getsize(db + s) for s in ("", "-wal", "-shm") if os.path.exists(db + s))
    _, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (largest + 8192, hard))
    for i in range(300):
        svc.events.record(LogEvent("command", clock.t, f"filler {i}", {"pad": "x" * 2000}))
    svc.events.flush(10.0)
    deadline = time.monotonic() + 10.0
    while svc.events.health()["writable"] and time.monotonic() < deadline:
        time.sleep(0.01)
    health = svc.events.health()
    try:
        gating_still_works(svc, clock)
        gating = "ok"
    except AssertionError as err:
        gating = f"failed: {err}"
    server = start_api(svc, ApiSettings(port=0), environ={})
    print(json.dumps({"health": health, "gating": gating, "port": server.port}), flush=True)
    sys.stdin.read()  # the parent closes stdin when done
    server.stop()
    svc.close(timeout_s=1.0)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

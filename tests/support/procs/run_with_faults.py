"""Child process: ``deepspatial run`` (the real ``deepspatial.run.run``) with two test-only fault hooks, for
tests/system/test_faults.py. Nothing in the product imports this; the hooks wrap the real parts from outside.

- SIGUSR1: the API dies: its process is killed (SIGKILL; ``api.isolation: process``, the default), or its
  uvicorn server exits and its thread ends (``thread``); the nodes go on.
- SIGUSR2: "the event-log disk is full" for this process: RLIMIT_FSIZE is set to the size of the largest
  file of ``DEEPSPATIAL_FAULT_DB`` (the database, its WAL and shm), so the next write that grows one fails
  with EFBIG (SIGXFSZ ignored), the way tests/support/procs/full_disk_service.py does it, no mount needed.
- ``DEEPSPATIAL_FAULT_FILE``: while that file exists the detector raises (a model session failing mid-run);
  remove it and the next frame runs the real model again.

Usage: ``python tests/support/procs/run_with_faults.py [deepspatial run arguments...]``; prints
``{"event": "api_stopped"}`` once the API thread has ended after SIGUSR1, ``{"event": "disk_full"}`` after
SIGUSR2.
"""
import os
import resource
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

import api.server  # noqa: E402
from api.process import ApiProcess  # noqa: E402
import deepspatial.model_store  # noqa: E402
from deepspatial.cli import main  # noqa: E402
from testbed.json_lines import say  # noqa: E402

_servers = []


class FaultyDetector:
    """The real detector, raising while the fault file exists."""

    def __init__(self, inner, flag: str) -> None:
        self._inner, self._flag = inner, flag

    def detect(self, image):
        if os.path.exists(self._flag):
            raise RuntimeError("injected fault: the model session failed")
        return self._inner.detect(image)

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def __repr__(self) -> str:
        return f"FaultyDetector({self._inner!r})"


def _install() -> None:
    real_start_api, real_open = api.server.start_api, deepspatial.model_store.open_detector

    def start_api(*args, **kwargs):
        server = real_start_api(*args, **kwargs)
        _servers.append(server)
        return server

    def open_detector(*args, **kwargs):
        return FaultyDetector(real_open(*args, **kwargs), os.environ["DEEPSPATIAL_FAULT_FILE"])

    api.server.start_api = start_api
    if os.environ.get("DEEPSPATIAL_FAULT_FILE"):
        deepspatial.model_store.open_detector = open_detector

    def kill_api(signum, frame) -> None:
        def stop() -> None:
            for s in _servers:
                if isinstance(s, ApiProcess):  # the API's own process dies, without a word to the supervisor
                    os.kill(s.pid, signal.SIGKILL)
                    deadline = time.monotonic() + 10.0
                    while s.running and time.monotonic() < deadline:
                        time.sleep(0.01)
                    continue
                s._server.should_exit = True  # isolation: thread
                if s._thread is not None:
                    s._thread.join(10.0)
            say(event="api_stopped", alive=any(s.running for s in _servers))
        threading.Thread(target=stop, daemon=True).start()

    def disk_full(signum, frame) -> None:
        db = os.environ["DEEPSPATIAL_FAULT_DB"]
        largest = max(os.path.getsize(db + s) for s in ("", "-wal", "-shm") if os.path.exists(db + s))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (largest, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
        say(event="disk_full", limit_bytes=largest)

    signal.signal(signal.SIGUSR1, kill_api)
    signal.signal(signal.SIGUSR2, disk_full)


if __name__ == "__main__":
    _install()
    sys.exit(main(["run", *sys.argv[1:]]))

"""Child process: a real SupervisorService with its API in a process of its own (api.process.ApiProcess).

Usage: ``python tests/support/procs/api_parent.py DB``. Prints one JSON line with the API's port and process id,
then serves until killed: tests/system/test_api_process.py kills this parent and checks the API process goes too.
"""
import json
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from api.server import start_api  # noqa: E402
from supervisor.build import build_service  # noqa: E402
from supervisor.config import ApiSettings, Config  # noqa: E402
from supervisor.events.writer import EventWriter  # noqa: E402


def main(db: str) -> int:
    svc = build_service(Config(), events=EventWriter(db))
    svc.start()
    server = start_api(svc, ApiSettings(port=0, isolation="process"), environ={})
    print(json.dumps({"port": server.port, "api_pid": server.pid}), flush=True)
    threading.Event().wait()  # until killed
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

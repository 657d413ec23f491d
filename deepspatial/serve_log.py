"""`deepspatial events serve`: the dashboard and the event pages over a finished event log, read-only.

The API (api/app.py) is built over a stand-in for the supervisor service: its history is the log, its status
says the run is over, its tracks are none, and a config change or a reset is refused (no token is given to
the app either, so PATCH /config and POST /supervisor/reset answer 403 before reaching it).
"""
from __future__ import annotations

import threading
from typing import Optional

from supervisor.config import Config, ConfigRefused
from supervisor.status import Status


class FinishedRun:
    """A ``SupervisorHandle`` (api/handle.py) over a closed log: nothing live, nothing changes."""

    def __init__(self, history, cfg: Config) -> None:
        self.history = history
        self._cfg = cfg
        self._status = Status(state="finished", policy=cfg.policy.kind,
                              events={"path": str(history.path), "writable": False, "read_only": True})

    def status(self) -> Status:
        return self._status

    def tracks(self) -> list[dict]:
        return []

    def config(self) -> Config:
        return self._cfg

    def apply_config(self, patch: dict, source: str = "local") -> Config:
        raise ConfigRefused("events serve is read-only: a finished log's configuration cannot change")

    def reset(self) -> bool:
        return False


#: Episodes whose picture and frame index are made before the first request (newest first).
WARM_EPISODES = 50


def _warm(app, history, out) -> None:
    """Draw the newest episodes' plots (which reads their recordings' frame indexes) into the API's media
    cache, so an event page fills at once instead of after a matplotlib import and a pass over the file."""
    rows = history.query(kind="collision", limit=10000)[-WARM_EPISODES:]
    for row in reversed(rows):
        try:
            app.state.media.plot_png(history, row["id"])
        except Exception:  # noqa: BLE001 - a bad recording is the page's to report, not the warm-up's
            continue
    print(f"{len(rows)} episode page(s) ready", file=out, flush=True)


def serve(history, cfg: Config, host: str, port: int, out, stop: Optional[threading.Event] = None) -> int:
    """Serve until Ctrl-C, SIGTERM (or ``stop``): prints the dashboard's address first."""
    import signal

    from api.app import create_app
    from api.server import ApiServer

    settings = cfg.api.model_copy(update={"enabled": True, "host": host, "port": port})
    app = create_app(FinishedRun(history, cfg), settings, None)
    server = ApiServer(app, host, port).start()
    print(f"serving {history.path} read-only at {server.url}/ (events: {server.url}/api/v1/events); "
          "Ctrl-C stops", file=out, flush=True)
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=_warm, args=(app, history, out), name="warm-episodes", daemon=True).start()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    print("stopped", file=out)
    return 0

"""A small in-memory stand-in for the supervisor service, for API cases that need control (a latched
fault, a chosen status). The product is proven against the real service in test_api_http.py."""
from __future__ import annotations

import csv
import io
import json
import threading

from supervisor.config import Config, merge


class FakeEvents:
    def __init__(self, rows=None, writable=True):
        self.rows = list(rows or [])
        self.writable = writable

    def _match(self, r, since_s=None, until_s=None, kind=None, horizon_s=None, class_name=None, track_id=None):
        return ((since_s is None or r["stamp_s"] >= since_s) and (until_s is None or r["stamp_s"] <= until_s)
                and (kind is None or r["kind"] == kind) and (horizon_s is None or r.get("horizon_s") == horizon_s)
                and (class_name is None or r.get("class_name") == class_name)
                and (track_id is None or r.get("track_id") == track_id))

    def query(self, *, after_id=None, limit=100, **f):
        out = [r for r in self.rows if (after_id is None or r["id"] > after_id) and self._match(r, **f)]
        return [{k: v for k, v in r.items() if k not in ("snapshot", "detail")} for r in out[:limit]]

    def get(self, event_id):
        return next((dict(r) for r in self.rows if r["id"] == event_id), None)

    def summary(self, **f):
        return []

    def export(self, fmt, **f):
        rows = self.query(limit=10**9, **f)
        if fmt == "json":
            yield json.dumps(rows)
            return
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=["id", "kind", "stamp_s"], extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
        yield buf.getvalue()

    def health(self):
        return {"writable": self.writable, "queue_depth": 0, "queue_size": 10, "dropped": 0, "written": len(self.rows),
                "last_error": None}


class FakeService:
    def __init__(self, state="clear", events=None):
        self._lock = threading.Lock()
        self.state = state
        self.latched = False
        self._config = Config()
        self.events = events or FakeEvents()
        self.extra_status = {}
        self.track_list = []

    def status(self):
        with self._lock:
            return {"state": self.state, "time_in_state_s": 1.0, "inputs_fresh": True, "model_loaded": True,
                    "event_log": self.events.health(), **self.extra_status}

    def tracks(self):
        return list(self.track_list)

    def config(self):
        return self._config

    def apply_config(self, patch):
        new = merge(self._config, patch)  # raises ConfigError, nothing changed
        self._config = new
        return new

    def reset(self):
        with self._lock:
            if not self.latched:
                return False
            self.latched, self.state = False, "starting"
            return True

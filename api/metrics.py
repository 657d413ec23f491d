"""Prometheus metrics: the supervisor's snapshot read at scrape time, plus the API's own request counts.

Each app gets its own CollectorRegistry (no global default registry), so two apps in one process, or
one test after another, never share or double-register metrics.
"""
from __future__ import annotations

import math
import time
from typing import Any, Iterable

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from supervisor.status import Status


def _number(value: Any) -> float | None:
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (int, float)) and math.isfinite(value):
        return float(value)
    return None


class SupervisorCollector(Collector):
    """Turns ``service.status()`` (supervisor/status.py) and ``service.history``'s Table II into metric
    families on every scrape."""

    def __init__(self, service) -> None:
        self.service = service

    def collect(self) -> Iterable:
        status: Status = self.service.status()
        yield from _state(status)
        yield from _decisions(status)
        yield from _inputs(status)
        yield _timings(status)
        yield from _counters(status)
        yield self._episodes()
        yield from _event_log(status)

    def _episodes(self):
        try:
            table = self.service.history.summary()
        except Exception:  # an unreadable log must not break the scrape; events_writable says why
            table = []
        episodes = CounterMetricFamily("deepspatial_collision_episodes", "predicted-collision episodes logged",
                                       labels=["horizon_s"])
        for row in table:
            if _number(row.get("count")) is not None:
                episodes.add_metric([f"{row['horizon_s']:g}"], float(row["count"]))
        return episodes


def _state(status: Status) -> Iterable:
    state = GaugeMetricFamily("deepspatial_state", "1 for the supervisor's current state", labels=["state"])
    state.add_metric([str(status.state)], 1.0)
    yield state
    since = _number(status.state_since_s)
    if since is not None:
        yield GaugeMetricFamily("deepspatial_state_since_seconds", "when the current state began (service clock)",
                                value=since)
    yield GaugeMetricFamily("deepspatial_fault_latched", "1 while a fault is latched", value=float(status.latched))


def _decisions(status: Status) -> Iterable:
    decision = status.decision
    current = GaugeMetricFamily("deepspatial_decision", "1 for the current decision", labels=["action"])
    current.add_metric([decision.action.value], 1.0)
    yield current
    yield GaugeMetricFamily("deepspatial_speed_scale", "speed scale of the current decision",
                            value=float(decision.speed_scale))
    decisions = CounterMetricFamily("deepspatial_decisions", "decisions taken, by action", labels=["action"])
    for action, n in sorted(status.decision_counts.items()):
        if _number(n) is not None:
            decisions.add_metric([str(action)], float(n))
    yield decisions


def _inputs(status: Status) -> Iterable:
    ages = GaugeMetricFamily("deepspatial_input_age_seconds", "age of the latest input", labels=["input"])
    rates = GaugeMetricFamily("deepspatial_input_rate_hz", "measured input rate", labels=["input"])
    counts = CounterMetricFamily("deepspatial_inputs", "inputs received", labels=["input"])
    for name, info in sorted(status.inputs.items()):
        for family, value in ((ages, info.age_s), (rates, info.rate_hz), (counts, info.count)):
            if _number(value) is not None:
                family.add_metric([str(name)], float(value))
    yield from (ages, rates, counts)


def _timings(status: Status):
    timing = GaugeMetricFamily(
        "deepspatial_latency_milliseconds", "processing latency by stage and statistic", labels=["stage", "stat"]
    )
    for stage, value in sorted(status.frame_timings_ms.items()):
        if isinstance(value, dict):
            for stat, v in sorted(value.items()):
                if _number(v) is not None:
                    timing.add_metric([str(stage), str(stat)], float(v))
        elif _number(value) is not None:
            timing.add_metric([str(stage), "last"], float(value))
    return timing


def _counters(status: Status) -> Iterable:
    yield CounterMetricFamily("deepspatial_dropped_frames", "camera frames dropped", value=status.dropped_frames)
    yield CounterMetricFamily("deepspatial_invalid_commands", "non-finite input commands (answered with zero)",
                              value=status.invalid_commands)
    yield GaugeMetricFamily("deepspatial_open_episodes", "predicted-collision episodes open now",
                            value=status.open_episodes)


def _event_log(status: Status) -> Iterable:
    for key, kind, doc in (
        ("written", CounterMetricFamily, "events written to the log"),
        ("dropped", CounterMetricFamily, "events dropped because the log queue was full"),
        ("queue_depth", GaugeMetricFamily, "events waiting to be written"),
        ("queue_size", GaugeMetricFamily, "capacity of the event queue"),
        ("writable", GaugeMetricFamily, "1 when the event log is writable"),
    ):
        v = _number(status.events.get(key))
        if v is not None:
            yield kind(f"deepspatial_events_{key}", doc, value=v)


class HttpMetrics:
    """Request count and duration per route template (never the raw path: bounded label cardinality)."""

    def __init__(self, registry: CollectorRegistry) -> None:
        self.requests = Counter(
            "deepspatial_http_requests", "API requests", ["method", "route", "code"], registry=registry
        )
        self.duration = Histogram(
            "deepspatial_http_request_duration_seconds", "API request handling time", ["route"], registry=registry,
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5),
        )


class HttpMetricsMiddleware:
    """ASGI middleware feeding HttpMetrics; streams are counted when their response starts."""

    def __init__(self, app, metrics: HttpMetrics, clock=time.perf_counter) -> None:
        self.app = app
        self.metrics = metrics
        self.clock = clock

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = self.clock()
        code = {"value": 500}

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                code["value"] = int(message["status"])
                self._observe(scope, code["value"], self.clock() - start)
            await send(message)

        await self.app(scope, receive, send_wrapper)

    def _observe(self, scope, code: int, elapsed_s: float) -> None:
        route = getattr(scope.get("route"), "path", None) or "unmatched"
        self.metrics.requests.labels(scope.get("method", "?"), route, str(code)).inc()
        self.metrics.duration.labels(route).observe(elapsed_s)


def build_registry(service) -> tuple[CollectorRegistry, HttpMetrics]:
    registry = CollectorRegistry(auto_describe=False)
    registry.register(SupervisorCollector(service))
    return registry, HttpMetrics(registry)

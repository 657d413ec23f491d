"""The supervisor under load over a real DDS graph (issue 7): ``benchmarks/load.py`` run and its figures checked.

50 tracked objects at 15 Hz on the tracks topic (the real tracker's output, replayed with fresh stamps),
commands at 20 Hz from the navigation stand-in and 200 API requests/s into ``deepspatial run --only
supervisor``. Checked: no command missed (every sequence number sent comes back traced, or, while the
gate is in fault, a zero follows within 0.5 s, or a newer command is answered within 0.5 s: the command
topics keep the last 5, so a process stalled for five periods loses the oldest), idle and under load; every API request answered 200, the supervisor's and the API process's RSS flat over the run, a clean exit with zero as
the last word. The gate's p99 (nav -> supervisor -> base) must stay within 2x of idle where the HTTP client
has cores of its own (>= 4); on a smaller machine client and supervisor share the cores, so there the
bound is the one the robot feels: the p99 answer well before the command timeout (``cmd_timeout_s``),
and the ratio is printed (on 2 cores it lands between 1.3x and 3.5x from run to run, README). The idle
baseline is as long as the load phase (60 s at most): a p99 over a few hundred idle commands is itself a
noisy figure. ``make test`` runs 20 s (``DEEPSPATIAL_LOAD_S``); ``make soak`` runs 60 s and then
``DEEPSPATIAL_SOAK_S`` (default 1800 s) and writes its figures to ``DEEPSPATIAL_SOAK_JSON`` when set.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from benchmarks.load import _print, run_load  # noqa: E402
from supervisor.config import Config  # noqa: E402

pytestmark = [pytest.mark.ros]


def _check(r: dict, rss_bound_kb: int) -> None:
    _print(r)
    # the tracks publisher is a process on the same starved cores: when it stalls past perception_timeout_s
    # the gate faults and answers zero (counted as answered_zero); a command with no answer at all is a miss
    for phase in ("idle", "load"):
        p = r[phase]
        assert p["sent"] > 0 and p["missed"] == 0, (phase, p)
    expected = r["duration_s"] * r["cmd_hz"]
    assert r["load"]["sent"] >= 0.8 * (expected - 2 * r["cmd_hz"]), r["load"]   # nav kept its rate
    api = r["api"]
    assert api["codes"] == {"200": api["requests"]}, api
    # the client's requests are planned for the load phase it was given; on a starved machine the phase runs
    # longer than planned, so the floor is the plan, not the stretched phase
    assert api["requests"] >= 0.95 * r["api_rate"] * (r["planned_s"] - 5.0), api
    assert r["rss_growth_kb"] <= rss_bound_kb, r["rss_kb"]
    ap = r["api_process"]   # the default api.isolation: process, sampled like the supervisor
    assert ap is not None and ap["rss_kb"]["samples"] >= 0.5 * r["duration_s"], ap
    assert ap["rss_growth_kb"] <= rss_bound_kb, ap["rss_kb"]
    assert r["supervisor_rc"] == 0 and r["stopped_with_zero"], r
    assert r["events"].get("transition", 0) >= 1, r["events"]
    if (r["cores"] or 1) >= 4:
        assert r["p99_ratio"] <= 2.0, (r["idle"], r["load"])
    else:
        assert r["load"]["p99_ms"] < Config().supervisor.cmd_timeout_s * 1e3, r["load"]


@pytest.mark.timeout(300)
def test_load_50_objects_20hz_commands_200_api_requests(tmp_path):
    duration_s = float(os.environ.get("DEEPSPATIAL_LOAD_S", "20"))
    r = run_load(duration_s=duration_s, idle_s=min(duration_s, 60.0), workdir=tmp_path)
    # the episode recorder's ring buffer fills with recording.before_s (10 s) of 50-track scenes during this
    # short run (measured: 17.6 MB growth under two CPU hogs): 8 MB over the old 16 MB bound for that warm-up;
    # the soak's bound checks that memory then stays flat
    _check(r, rss_bound_kb=24 * 1024)


@pytest.mark.soak
@pytest.mark.timeout(400)
def test_load_60s(tmp_path):
    """The issue's 60 s figure (make soak; make test runs the 20 s one)."""
    _check(run_load(duration_s=60.0, idle_s=60.0, workdir=tmp_path), rss_bound_kb=16 * 1024)


@pytest.mark.soak
@pytest.mark.timeout(int(float(os.environ.get("DEEPSPATIAL_SOAK_S", "1800"))) + 900)
def test_load_soak(tmp_path):
    duration_s = float(os.environ.get("DEEPSPATIAL_SOAK_S", "1800"))
    r = run_load(duration_s=duration_s, idle_s=60.0, workdir=tmp_path, progress=lambda s: print(s, flush=True))
    out = os.environ.get("DEEPSPATIAL_SOAK_JSON")
    if out:
        Path(out).write_text(json.dumps(r, indent=1))
    _check(r, rss_bound_kb=32 * 1024)

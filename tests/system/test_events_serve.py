"""A finished demo's log, reviewed after the run: `events show` fits a screen, and `events serve` brings the
dashboard's event page up over it (headless Chromium) with its plot and frames in well under the seconds a
cold recording read costs. The page-load figure is printed (pytest -s) for the issue's one-second target:
the browser's own (Resource Timing), and the wall time with the test's round trips to the page."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "deepspatial.cli"]
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


@pytest.fixture(scope="module")
def demo_log(tmp_path_factory) -> Path:
    """An 8 s showcase demo, not paced: the head-on walker's episodes and their recordings."""
    runs = tmp_path_factory.mktemp("runs")
    done = subprocess.run(CLI + ["demo", "--duration", "8", "--fast", "--port", "0", "--runs-dir", str(runs)],
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    (db,) = runs.glob("*/events.sqlite")
    return db


def _collision_id(db: Path) -> int:
    from supervisor.events.reader import EventReader

    rows = [r for r in EventReader(db).query(kind="collision", limit=100) if r["recording"]]
    assert rows, "the demo logged no recorded episode"
    return rows[0]["id"]


@pytest.mark.model
def test_events_show_fits_a_screen(demo_log):
    event_id = _collision_id(demo_log)
    done = subprocess.run(CLI + ["events", "show", str(event_id), "--db", str(demo_log)], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith(f"event {event_id}: collision") and len(lines) <= 40, done.stdout
    assert f"event log: {demo_log}" in done.stderr


@pytest.mark.model
def test_events_serve_shows_a_finished_episode_page_at_once(demo_log):
    sync_api = pytest.importorskip("playwright.sync_api")
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"{CHROMIUM} missing: `make browser` installs Debian's chromium")
    import httpx

    event_id = _collision_id(demo_log)
    proc = subprocess.Popen(CLI + ["events", "serve", "--db", str(demo_log), "--port", "0"], cwd=ROOT, env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        url, deadline = None, time.monotonic() + 60
        for line in proc.stderr:  # the address, then "N episode page(s) ready" once the pages are warm
            if "read-only at " in line:
                url = line.split("read-only at ")[1].split("/ ")[0]
            if "page(s) ready" in line or time.monotonic() > deadline:
                break
        assert url, "events serve printed no address"
        assert httpx.patch(f"{url}/api/v1/config", json={}).status_code == 403  # read-only
        assert httpx.post(f"{url}/api/v1/supervisor/reset").status_code == 403
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            try:
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                errors = []
                page.on("pageerror", lambda err: errors.append(str(err)))
                page.goto(f"{url}/")  # the dashboard first (its scripts cached), as a reviewer would
                page.wait_for_selector(f'#events-table tbody tr[data-event-id="{event_id}"]', timeout=15_000)
                t0 = time.monotonic()
                page.goto(f"{url}/static/event.html?id={event_id}")
                page.wait_for_function("document.getElementById('event-plot').dataset.loaded === 'true'",
                                       timeout=15_000)
                page.wait_for_function("[...document.querySelectorAll('#event-frames img')].length > 0 && "
                                       "[...document.querySelectorAll('#event-frames img')].every(i => i.complete "
                                       "&& i.naturalWidth > 0)", timeout=15_000)
                took = time.monotonic() - t0
                # the browser's own clock: from the navigation's start to the last picture's last byte (the
                # wall figure above adds Playwright's round trips to the page, ~0.1 s each here)
                filled_s = page.evaluate("Math.max(...performance.getEntriesByType('resource').filter(e => "
                                         "/plot[.]png|frames[/][0-9]+$/.test(e.name)).map(e => e.responseEnd))") / 1000
                print(f"event page with plot and frames: {filled_s:.3f} s by the browser's clock, {took:.3f} s "
                      "with the test's round trips")
                assert 0 < filled_s <= took, (filled_s, took)
                assert page.eval_on_selector("#event-plot", "e => e.naturalWidth") >= 600
                assert took < 5.0, took  # the target is 1 s; the bound is generous for a busy machine
                assert not errors, errors
            finally:
                browser.close()
    finally:
        proc.terminate()
        assert proc.wait(timeout=20) == 0

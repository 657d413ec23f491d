"""The dashboard in a real headless Chromium (Debian's, driven by Playwright), over the running service
fed a scripted scene through its real methods: a person walks at the robot until the supervisor stops.
The page must show the robot, the track with its three predicted points, and the banner turning to
``stopped``. A screenshot is saved as artifacts/dashboard.png."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from testbed.api_live import real_service, scene_player, serve
from testbed.ros_harness import wait_until

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"

pytestmark = pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK),
                                reason=f"{CHROMIUM} missing: `make browser` installs Debian's chromium")


def _dataset(page, selector):
    return page.eval_on_selector(selector, "e => ({...e.dataset})")


def test_dashboard_shows_the_scene_and_the_stop(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    with real_service(tmp_path) as service, serve(service, stream_hz=10.0) as client, \
            scene_player(service) as scene, sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 900})
            errors = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.goto(f"{client.base_url}/")
            page.wait_for_function("document.getElementById('stream-status').dataset.connected === 'true'",
                                   timeout=10_000)
            page.wait_for_function("document.getElementById('state-banner').dataset.state === 'clear'",
                                   timeout=15_000)  # inputs fresh, nothing in view: commands pass
            scene.approach()  # the person appears far away, walking at the robot
            page.wait_for_function(
                "(() => { const d = document.getElementById('scene').dataset;"
                " return d.robotDrawn === 'true' && Number(d.trackCount) >= 2 && Number(d.predictionCount) >= 3; })()",
                timeout=15_000)
            person = page.eval_on_selector("#track-list li[data-class-name='person']", "e => ({...e.dataset})")
            assert person["shape"] == "arrow" and int(person["predictionCount"]) == 3
            plant = page.eval_on_selector("#track-list li[data-class-name='potted plant']", "e => ({...e.dataset})")
            assert plant["shape"] == "circle" and int(plant["predictionCount"]) == 0
            assert _dataset(page, "#state-banner")["state"] != "stopped" or service.state.value == "stopped"
            page.wait_for_function("document.getElementById('state-banner').dataset.state === 'stopped'",
                                   timeout=15_000)
            assert page.inner_text("#state-banner").strip().lower() == "stopped"
            assert "state-stopped" in page.get_attribute("#state-banner", "class")
            page.wait_for_function("Number(document.getElementById('scene').dataset.collisionCount) >= 1",
                                   timeout=10_000)
            page.wait_for_function("document.querySelectorAll('#events-table tbody tr').length >= 1", timeout=10_000)
            page.wait_for_function("document.getElementById('horizon-plot').dataset.bars !== ''", timeout=10_000)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard.png"), full_page=True)
            assert not errors, errors
        finally:
            browser.close()


def test_openapi_docs_render_offline(tmp_path):
    """Swagger UI from the wheel's own files (the test machine has no route to any CDN)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with real_service(tmp_path) as service, serve(service) as client, sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page()
            external = []
            page.on("request", lambda req: external.append(req.url)
                    if not req.url.startswith(str(client.base_url)) and not req.url.startswith("data:") else None)
            page.goto(f"{client.base_url}/docs")
            page.wait_for_selector(".information-container .title", timeout=15_000)
            assert "DeepSpatial supervisor API" in page.inner_text(".information-container .title")
            page.wait_for_selector("[data-path='/api/v1/events/summary']", timeout=10_000)
            assert not external, external
        finally:
            browser.close()


def test_an_event_row_opens_the_event_page_with_its_picture_and_frames(tmp_path):
    """The events table links each episode to its page: the `events plot` picture and the recorded frames.
    A screenshot is saved as artifacts/event_page.png (docs/event_page.png is one of them)."""
    import threading
    import time

    import numpy as np
    from skimage import data

    from supervisor.config import Config, merge

    sync_api = pytest.importorskip("playwright.sync_api")
    photo = np.ascontiguousarray(data.astronaut()[::1, ::1])  # 512x512 RGB: a person, as a camera would see one
    cfg = merge(Config(), {"recording": {"before_s": 4.0, "after_s": 1.0, "frame_hz": 4.0}})
    with real_service(tmp_path, config=cfg) as service, serve(service) as client, scene_player(service) as scene, \
            sync_api.sync_playwright() as pw:
        stop = threading.Event()

        def camera():
            while not stop.is_set():
                service.on_image(time.time(), photo)
                stop.wait(0.1)

        feeder = threading.Thread(target=camera, daemon=True)
        feeder.start()
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            time.sleep(0.1)
            scene.approach()
            def recorded():
                """An episode whose own recording is on disk (written 1 s after it opens): its id. (The scene
                goes on, so a newer episode, still being recorded, may head the table: open this one's row.)"""
                done = [e for e in service.history.query(kind="collision", limit=100)
                        if e["recording"] and Path(e["recording"]).is_file()]
                return done[-1]["id"] if done else None

            event_id = wait_until(recorded, 30.0, what=f"an episode's recording written: {service.recorder.health()}")
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            errors = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.goto(f"{client.base_url}/")
            row = f'#events-table tbody tr.kind-collision[data-event-id="{event_id}"] a'
            page.wait_for_selector(row, timeout=15_000)
            page.click(row)
            page.wait_for_function("document.getElementById('event-status').dataset.loaded === 'true'",
                                   timeout=15_000)
            page.wait_for_function("document.getElementById('event-plot').dataset.loaded === 'true'",
                                   timeout=15_000)
            assert page.eval_on_selector("#event-plot", "e => e.naturalWidth") >= 600
            n = int(_dataset(page, "#event-frames")["frameCount"])
            assert n >= 4, n  # 4 Hz over the seconds before and after the stop
            page.wait_for_function("[...document.querySelectorAll('#event-frames img')].every(i => i.complete "
                                   "&& i.naturalWidth > 0)", timeout=15_000)
            assert "person" in page.inner_text("#event-title")
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "event_page.png"), full_page=True)
            assert not errors, errors
        finally:
            stop.set()
            browser.close()
